"""errors.run_cli / cli_main: the one runner of every console program's main."""
import pytest

from fpc_ros.errors import DatasetError, cli_main, run_cli


def test_fpc_error_is_one_line_and_exit_2(capsys):
    def body(argv):
        raise DatasetError(f"{argv[0]}: no such sequence")
    assert run_cli(body, ["seq9"]) == 2
    assert capsys.readouterr().err == "error: seq9: no such sequence\n"


def test_exit_code_of_the_body_and_bugs_pass_through():
    assert run_cli(lambda argv: 130, None) == 130
    with pytest.raises(ZeroDivisionError):
        run_cli(lambda argv: 1 // 0, None)


def test_decorator_form(capsys):
    @cli_main
    def main(argv=None) -> int:
        """doc"""
        if argv:
            raise DatasetError("bad")
        return 0
    assert main() == 0 and main.__doc__ == "doc"
    assert main(["x"]) == 2 and capsys.readouterr().err == "error: bad\n"


def test_every_console_script_main_goes_through_the_runner():
    """Each console script's main is decorated with cli_main (read from the source: no import, so the
    torch-only mains are checked without torch), and no copy of the runner's except block is left."""
    import ast
    import re
    from pathlib import Path
    root = Path(__file__).resolve().parents[2]
    targets = re.findall(r'"(fpc_\w+) = ([\w.]+):main"', (root / "setup.py").read_text())
    assert len(targets) >= 14
    for script, module in targets:
        tree = ast.parse((root / (module.replace(".", "/") + ".py")).read_text())
        main = next(n for n in tree.body if isinstance(n, ast.FunctionDef) and n.name == "main")
        assert [d.id for d in main.decorator_list if isinstance(d, ast.Name)] == ["cli_main"], script
        handlers = [h for h in ast.walk(tree) if isinstance(h, ast.ExceptHandler) and isinstance(h.type, ast.Name)
                    and h.type.id == "FpcError" and any(isinstance(x, ast.Return) and isinstance(x.value, ast.Constant)
                                                        and x.value.value == 2 for x in h.body)]
        assert not handlers, f"{module}: an 'except FpcError: print; return 2' copy of the runner"

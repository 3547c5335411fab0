"""results_doc: a dataset path that is a file (not a folder) is skipped as absent, and a dataset whose
preset file is missing is evaluated with config/fpc_vo.yaml (fpc_convert and fpc_eval stood in)."""
from pathlib import Path

from test_results_doc import in_repo  # noqa: F401  (fixture)

from fpc_ros.datasets import convert
from fpc_ros.tools import evaluate
from fpc_ros.tools import results_doc as rd


def test_a_file_in_place_of_a_dataset_folder_is_skipped(tmp_path, in_repo):  # noqa: F811
    data = tmp_path / "data"
    data.mkdir()
    (data / "kitti").write_text("not a folder")
    doc = tmp_path / "doc.md"
    assert rd.main(["--data", str(data), "--work", str(tmp_path / "w"), "--doc", str(doc),
                    "--frontend", "classical"]) == 0
    assert f"## kitti06\n\nskipped: {data / 'kitti'} is absent.\n" in doc.read_text()


def test_a_missing_preset_falls_back_to_the_default_config(tmp_path, in_repo, monkeypatch):  # noqa: F811
    data = tmp_path / "data"
    (data / "kitti").mkdir(parents=True)
    monkeypatch.setattr(rd, "DATASETS", (("kitti06", ["kitti", "kitti"], "config/no_such_preset.yaml", "KITTI"),))
    configs = []
    monkeypatch.setattr(convert, "main", lambda argv: 0)

    def fake_evaluate(mode, bag, out_dir, frontends, config, **kw):
        configs.append(config)
        return {"markdown": f"## {Path(bag).name}\n"}

    monkeypatch.setattr(evaluate, "evaluate", fake_evaluate)
    assert rd.main(["--data", str(data), "--work", str(tmp_path / "w"), "--doc", str(tmp_path / "doc.md"),
                    "--frontend", "classical", "--mode", "offline"]) == 0
    assert configs == ["config/fpc_vo.yaml"]

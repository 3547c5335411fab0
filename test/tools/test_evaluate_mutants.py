"""fpc_eval's shell (fpc_ros/tools/evaluate.py) without a VO run: the parser, main's call and last lines
with evaluate() stood in, the live node's command line, the mount read from the params file, the domain
default, and evaluate()'s argument checks before any work; run_live wired to stand-ins (nodes, executor, Recorder,
Player, the fpc_vo process) on a simulated clock, and evaluate() with stand-in runs and report."""
import sys
import time
from pathlib import Path

import pytest

from fpc_ros.errors import DatasetError, InputError
from fpc_ros.tools import evaluate as ev
from fpc_ros.tools.record import DEFAULT_BASE_T_CAMERA
from standins import stand_in_executor


def test_parser_defaults_and_help():
    p = ev.build_parser()
    a = p.parse_args(["offline", "bag", "--out", "o"])
    assert (a.mode, a.bag, a.out, a.config, a.frontend, a.rate, a.no_lockstep, a.pairs, a.no_plots, a.no_progress) == \
        ("offline", "bag", Path("o"), "config/fpc_vo.yaml", ["fpc_net"], 1.0, False, False, False, False)
    for bad in (["sideways", "bag", "--out", "o"], ["offline", "bag"], ["offline", "bag", "--out", "o", "--rate", "0"],
                ["offline", "bag", "--out", "o", "--frontend", "nope"]):
        with pytest.raises(SystemExit):
            p.parse_args(bad)
    text = " ".join(p.format_help().split())
    assert text.startswith("usage: fpc_eval ")
    assert "also run the paper's pair protocol (KLT-chosen pairs, P3P-RANSAC error vs inlier matches)" in text
    assert "score the stereo odometry on a bag, offline or live" in text and "fpc_eval live out/kitti06_bag" in text


def test_main_passes_every_option_and_prints_the_report(monkeypatch, capsys, tmp_path):
    seen = {}

    def fake(mode, bag, out, frontends, config, **kw):
        seen.update(mode=mode, bag=bag, out=out, frontends=frontends, config=config, **kw)
        return {"markdown": "| report |", "files": ["a", "b", "c"]}
    monkeypatch.setattr(ev, "evaluate", fake)
    out = tmp_path / "o"
    argv = ["both", "bag", "--out", str(out), "--frontend", "sift", "orb", "--config", "c.yaml", "--rate", "2",
            "--no-lockstep", "--pairs", "--no-plots", "--no-progress"]
    assert ev.main(argv) == 0
    assert seen == {"mode": "both", "bag": "bag", "out": out, "frontends": ["sift", "orb"], "config": "c.yaml",
                    "rate": 2.0, "lockstep": False, "progress": False, "plots": False, "pairs": True,
                    "command": "fpc_eval " + " ".join(argv)}
    assert capsys.readouterr().out.splitlines() == ["| report |", f"wrote {out}/results.md, results.json and 3 files"]
    ev.main(["offline", "bag", "--out", str(out)])
    assert (seen["lockstep"], seen["progress"], seen["plots"], seen["pairs"]) == (True, True, True, False)


def test_node_command_uses_reliable_inputs_and_the_params_file(tmp_path):
    cfg = tmp_path / "c.yaml"
    cfg.write_text("{}\n")
    cmd = ev.node_command("sift", cfg, ["-p", "x:=1"])
    assert cmd == [sys.executable, "-m", "fpc_ros.ros.node", "--ros-args", "--params-file", str(cfg),
                   "-p", "frontend:=sift", "-p", "node.image_qos:=reliable", "-p", "node.qos_depth:=20",
                   "-p", "node.path_max_length:=0", "-p", "x:=1"]
    assert "--params-file" not in ev.node_command("orb", tmp_path / "absent.yaml")
    assert "--params-file" not in ev.node_command("orb", None)


def test_the_mount_comes_from_the_params_file_when_it_sets_one(tmp_path):
    assert ev._node_base_T_camera(None) == DEFAULT_BASE_T_CAMERA
    assert ev._node_base_T_camera(tmp_path / "absent.yaml") == DEFAULT_BASE_T_CAMERA
    cfg = tmp_path / "c.yaml"
    cfg.write_text("/**:\n  ros__parameters:\n    node:\n      base_T_camera: [1, 2, 3, 0, 0, 0, 1]\n")
    assert ev._node_base_T_camera(cfg) == (1.0, 2.0, 3.0, 0.0, 0.0, 0.0, 1.0)
    cfg.write_text("/**:\n  ros__parameters:\n    node:\n      queue: all\n")
    assert ev._node_base_T_camera(cfg) == DEFAULT_BASE_T_CAMERA
    cfg.write_text("/**:\n  ros__parameters:\n    frontend: sift\n")
    assert ev._node_base_T_camera(cfg) == DEFAULT_BASE_T_CAMERA


def test_default_domain_follows_ros_domain_id_or_the_pid(monkeypatch):
    monkeypatch.setenv("ROS_DOMAIN_ID", "17")
    assert ev._default_domain() == "17"
    monkeypatch.delenv("ROS_DOMAIN_ID")
    d = int(ev._default_domain())
    assert 80 <= d < 100


def test_evaluate_checks_mode_and_out_before_any_work(tmp_path):
    with pytest.raises(InputError, match=r"^mode must be offline, live or both, got 'sideways'$"):
        ev.evaluate("sideways", tmp_path / "bag", tmp_path / "o")
    f = tmp_path / "file"
    f.write_text("x")
    with pytest.raises(InputError, match=rf"^--out {f}: is an existing file; give a folder"):
        ev.evaluate("offline", tmp_path / "bag", f)
    assert ev.IMAGE_TOPICS == ("/stereo/left/image_raw", "/stereo/right/image_raw")
    assert ev.INFO_TOPICS == ("/stereo/left/camera_info", "/stereo/right/camera_info")


# --- run_live on stand-ins: no DDS, no fpc_vo process; a simulated clock for its waits --------------------
class _Clock:
    """evaluate's time: the test's thread advances it by what it sleeps; the spin and watchdog threads sleep
    briefly for real and leave it."""

    def __init__(self, poll_s=None):
        import threading
        self.t, self.main, self.poll_s = 0.0, threading.main_thread(), poll_s

    def monotonic(self):
        return self.t

    perf_counter = monotonic

    def sleep(self, s):
        import threading
        import time
        if threading.current_thread() is self.main:
            # poll_s: the 50 ms polls take a binary-exact step instead, so that a deadline is met exactly
            self.t += self.poll_s if self.poll_s is not None and s == 0.05 else s
        time.sleep(0.0002)


def _live(monkeypatch, tmp_path, *, odom=3, sent=3, ack_timeouts=0, diag=None, exit_code=None, exit_during=None,
          poll_s=None, out_dir="out", **kw):
    """run_live with stand-ins for rclpy's nodes and executor, the Recorder, the Player and the fpc_vo process;
    returns (run, what the stand-ins saw)."""
    import subprocess
    import threading
    from types import SimpleNamespace

    import rclpy.executors
    import rclpy.node
    import rclpy.signals

    from fpc_ros.tools import record, replay
    seen = {"subs": {}}
    clock = _Clock(poll_s)
    monkeypatch.setattr(ev, "time", clock)
    monkeypatch.setenv("ROS_DOMAIN_ID", "0")

    class Node:
        def __init__(self, name, context):
            seen.setdefault("nodes", []).append(name)

        def create_subscription(self, _type, topic, cb, _qos):
            seen["subs"][topic] = cb

        def destroy_node(self):
            pass

    Exec = stand_in_executor(lambda timeout_sec: time.sleep(0.0002))

    class Proc:
        def __init__(self, cmd, env, stdout, stderr):
            seen.update(cmd=cmd, env=env, stdout=stdout, stderr=stderr, proc=self)
            self.returncode = exit_code
            if exit_code is not None:
                stdout.write("rclpy up\nstarting\nparameter top_k: must be >= 1\nbye\n")

        def poll(self):
            return self.returncode

        def send_signal(self, sig):
            seen["signal"] = sig
            self.returncode = 0

        def wait(self, timeout=None):
            return self.returncode

    class Recorder:
        def __init__(self, node, bag, opts):
            seen.update(rec_bag=bag, rec_opts=opts)
            self.subs = {"/odom": 1}
            self.summary = SimpleNamespace(counts={"/odom": odom} if odom is not None else {})

        def discover(self):
            seen["discovered"] = True

        def close(self, tum):
            seen["tum"] = tum

        def trajectory(self):
            return "the recorded trajectory"

    class Player:
        def __init__(self, node, bag, opts):
            seen.update(player_bag=bag, opts=opts)
            self.publishers = {t: SimpleNamespace(get_subscription_count=lambda: 1)
                               for t in ev.IMAGE_TOPICS + ev.INFO_TOPICS}
            self.stop = threading.Event()

        def run(self):
            seen["threads"] = {t.name: t.daemon for t in threading.enumerate()}
            seen["signals_in_run"] = rclpy.signals.get_current_signal_handlers_options()
            seen["run_at"] = clock.t
            if exit_during is not None:                   # the node dies mid-replay
                seen["stdout"].write("frame 2\nframe 3\nout of memory\nbye\n")
                seen["proc"].returncode = exit_during
            if diag is not None:
                st = SimpleNamespace(name="fpc_vo: odometry",
                                     values=[SimpleNamespace(key=k, value=v) for k, v in diag.items()])
                seen["subs"]["/diagnostics"](SimpleNamespace(status=[st]))
            return replay.ReplaySummary(bag=str(bag), sent={ev.IMAGE_TOPICS[0]: sent}, ack_timeouts=ack_timeouts)

        def close(self):
            seen["player_closed"] = True

    monkeypatch.setattr(rclpy.node, "Node", Node)
    monkeypatch.setattr(rclpy.executors, "SingleThreadedExecutor", Exec)
    monkeypatch.setattr(ev, "subprocess", SimpleNamespace(Popen=Proc, STDOUT=subprocess.STDOUT,
                                                          TimeoutExpired=subprocess.TimeoutExpired))
    monkeypatch.setattr(record, "Recorder", Recorder)
    monkeypatch.setattr(replay, "Player", Player)
    bag = tmp_path / "bag"
    seen["signals_before"] = rclpy.signals.get_current_signal_handlers_options()
    run = ev.run_live(bag, "sift", tmp_path / out_dir, progress=False, domain_id="42", **kw)
    seen["bag"] = bag
    return run, seen


def test_live_run_wires_the_node_the_recorder_and_the_replay(monkeypatch, tmp_path):
    cfg = tmp_path / "c.yaml"
    cfg.write_text("/**:\n  ros__parameters:\n    node:\n      base_T_camera: [1, 2, 3, 0, 0, 0, 1]\n")
    monkeypatch.delenv("PYTHONPATH", raising=False)
    (tmp_path / "out").mkdir()                                # an existing folder is written into
    run, seen = _live(monkeypatch, tmp_path, config_path=cfg, n_input=5)
    out = tmp_path / "out"
    assert seen["cmd"] == ev.node_command("sift", cfg)
    assert seen["env"]["PYTHONPATH"] == str(Path(ev.__file__).resolve().parents[2])
    assert seen["env"]["ROS_DOMAIN_ID"] == "42"
    assert seen["stdout"].name == str(out / "live_sift_node.log") and seen["stderr"] is not None
    o = seen["rec_opts"]
    assert (seen["rec_bag"], o.topics, o.trajectory_topic, o.overwrite, o.base_T_camera) == \
        (out / "live_sift_record", ("/odom", "/diagnostics"), "/odom", True, (1.0, 2.0, 3.0, 0.0, 0.0, 0.0, 1.0))
    p = seen["opts"]
    assert (seen["player_bag"], p.rate, p.topics, p.qos, p.depth, p.progress, p.ack_topic, p.ack_after,
            p.ack_timeout_s, p.prime, p.loop, p.max_loops) == \
        (seen["bag"], 1.0, ev.IMAGE_TOPICS + ev.INFO_TOPICS, "reliable", 100, False, "/odom", ev.IMAGE_TOPICS[0],
         30.0, ev.INFO_TOPICS, False, 0)
    assert seen["nodes"] == ["fpc_eval_record", "fpc_eval_replay"] and seen["discovered"]
    assert seen["threads"]["fpc_eval_spin"] and seen["threads"]["fpc_eval_watchdog"]   # both daemons
    assert seen["run_at"] == 0.5                              # half a second for matching to settle
    assert seen["tum"] == out / "live_sift_recorded.tum" and seen["player_closed"]
    assert seen["signal"] == ev.signal.SIGINT                 # the node is stopped with SIGINT
    assert seen["signals_in_run"] == seen["signals_before"]   # rclpy installs no signal handler of its own
    assert (run.mode, run.frontend, run.n_input, run.est) == ("live", "sift", 5, "the recorded trajectory")
    assert run.notes[0].startswith("node: -m fpc_ros.ros.node --ros-args --params-file ") and \
        run.notes[0].endswith("(ROS_DOMAIN_ID=42); log live_sift_node.log")
    assert run.notes[1] == "replay: 3 left images sent, x1 rate, lockstep on /odom (0 timeouts)"
    assert run.notes[2] == "no /diagnostics received from the node: drop counters unknown"


def test_live_run_keeps_the_users_pythonpath_after_the_checkout(monkeypatch, tmp_path):
    monkeypatch.setenv("PYTHONPATH", "/else")
    import os
    _, seen = _live(monkeypatch, tmp_path, out_dir="new/deeper/out")     # its parents are made too
    assert seen["stdout"].name == str(tmp_path / "new/deeper/out/live_sift_node.log")
    assert seen["env"]["PYTHONPATH"] == str(Path(ev.__file__).resolve().parents[2]) + os.pathsep + "/else"


def test_live_run_reads_the_nodes_counters_and_offset_from_its_diagnostics(monkeypatch, tmp_path):
    diag = {"processed": "3", "dropped": "0", "lost": "1", "step_errors": "x", "right_cx_offset_px": "0.25",
            "right_cx_estimate_px": "0.3", "other": "7"}
    run, _ = _live(monkeypatch, tmp_path, diag=diag)
    assert run.counters == {"processed": 3, "dropped": 0, "lost": 1}
    assert run.right_cx_offset_px == 0.25
    assert run.notes[2] == "node counters: processed 3, dropped 0, lost 1"
    assert run.notes[3] == ("right camera offset self-calibrated: +0.250 px at the last frame (estimate 0.3 px): the "
                            "calibration leaves a disparity bias of that size (bundle.estimate_right_cx)")
    run, _ = _live(monkeypatch, tmp_path, diag={"processed": "3"})
    assert run.right_cx_offset_px != run.right_cx_offset_px    # NaN: no offset said
    run, _ = _live(monkeypatch, tmp_path, diag={"right_cx_offset_px": "n/a"})
    assert run.right_cx_offset_px is None and run.counters == {}


@pytest.mark.parametrize("lockstep,odom,sent,timeouts,waited", [
    (True, 3, 3, 0, 0.0),        # every frame answered: no wait
    (True, 2, 3, 0, 5.0),        # one answer short: up to 5 s for it
    (True, 2, 3, 1, 0.0),        # ... unless that frame timed out in the lockstep
    (True, None, 1, 0, 5.0),     # nothing recorded on /odom yet
    (False, 0, 3, 0, 30.0),      # on the bag's clock: up to 30 s
])
def test_live_run_waits_for_the_last_answers_only_as_long_as_its_mode_allows(monkeypatch, tmp_path, lockstep, odom,
                                                                               sent, timeouts, waited):
    run, _ = _live(monkeypatch, tmp_path, odom=odom, sent=sent, ack_timeouts=timeouts, lockstep=lockstep,
                   poll_s=0.0625)
    assert run.wall_s == waited                              # up to the deadline, not a poll past it
    assert run.notes[1].endswith("lockstep on /odom (%d timeouts)" % timeouts if lockstep else "bag timing")


def test_a_node_that_exits_before_the_replay_is_an_error_with_its_last_lines(monkeypatch, tmp_path):
    with pytest.raises(InputError, match=r"^fpc_vo exited with code 1 before the replay: starting \| parameter "
                                         r"top_k: must be >= 1 \| bye$"):
        _live(monkeypatch, tmp_path, exit_code=1)
    with pytest.raises(InputError, match=r"^fpc_vo exited with code -9 during the replay: frame 3 \| out of "
                                         r"memory \| bye$"):
        _live(monkeypatch, tmp_path, exit_during=-9)


@pytest.mark.parametrize("loops", [2, 3])
def test_a_live_run_of_several_passes_loops_the_replay(monkeypatch, tmp_path, loops):
    _, seen = _live(monkeypatch, tmp_path, loops=loops, rate=4.0, lockstep=False, frame_timeout_s=7.0)
    p = seen["opts"]
    assert (p.loop, p.max_loops, p.rate, p.ack_topic, p.ack_after, p.ack_timeout_s) == (True, loops, 4.0, "", "", 7.0)


# --- evaluate() on stand-ins for the sequence, the runs and the report ------------------------------------------
def _evaluate(monkeypatch, tmp_path, mode="both", report_error=None, pairs=False, ground_truth=None, rate=2.0):
    from types import SimpleNamespace

    from fpc_ros.eval import vo_eval
    seen = {}
    class Seq(SimpleNamespace):
        def __len__(self):
            return 4
    seq = Seq(name="seq", skipped=["2 repeated stamps left out"], ground_truth=ground_truth)
    from fpc_ros.core import frontends
    from fpc_ros.eval import pairs as pairs_mod
    monkeypatch.setattr(frontends, "make_frontend", lambda cfg: f"{cfg.frontend} front end")
    monkeypatch.setattr(pairs_mod, "evaluate_pairs", lambda s, fes, base, progress: seen.setdefault(
        "pair_call", (s, fes, base.frontend, base.path, progress)) and "pair results")
    monkeypatch.setattr(ev, "_sequence", lambda bag: seen.setdefault("bag", bag) and seq)
    monkeypatch.setattr(vo_eval, "load_odometry_config",
                        lambda path, fe=None: (SimpleNamespace(frontend=fe, path=path), "c"))
    def offline(s, cfg, progress):
        seen["offline_progress"] = progress
        return vo_eval.Run("offline", cfg.frontend, None, 4)
    monkeypatch.setattr(vo_eval, "run_offline", offline)
    def live(bag, fe, out, cfg, **kw):
        seen["live"] = dict(bag=bag, fe=fe, out=out, cfg=cfg, **kw)
        return vo_eval.Run("live", fe, None, kw["n_input"])
    monkeypatch.setattr(ev, "run_live", live)
    monkeypatch.setattr(vo_eval, "compare_runs", lambda a, b: (a.mode, b.mode))

    def report(out_dir, name, s, runs, comparisons, **kw):
        if report_error is not None:
            raise report_error
        seen.update(out=out_dir, name=name, seq=s, runs=[r.label for r in runs], comparisons=comparisons,
                    n_input=runs[-1].n_input, **kw)
        return {"markdown": "", "files": []}
    monkeypatch.setattr(vo_eval, "write_report", report)
    doc = ev.evaluate(mode, tmp_path / "bag", tmp_path / "out", ["sift"], "c.yaml", progress=False,
                      plots=False, command="fpc_eval both", pairs=pairs, **({} if rate is None else {"rate": rate}))
    return doc, seen, seq


def test_evaluate_compares_offline_with_live_and_says_the_inputs_notes(monkeypatch, tmp_path, capsys):
    (tmp_path / "out").mkdir()                                   # an existing folder is fine
    _, seen, seq = _evaluate(monkeypatch, tmp_path)
    assert seen["bag"] == tmp_path / "bag"
    assert (seen["out"], seen["name"], seen["seq"]) == (tmp_path / "out", "seq", seq)
    assert seen["runs"] == ["sift offline", "sift live"] and seen["comparisons"] == [("offline", "live")]
    assert seen["n_input"] == 4 and seen["offline_progress"] is False
    assert seen["live"] == dict(bag=tmp_path / "bag", fe="sift", out=tmp_path / "out", cfg="c.yaml", rate=2.0,
                                lockstep=True, progress=False, n_input=4)
    assert (seen["plots"], seen["command"], seen["pairs"]) == (False, "fpc_eval both", None)
    assert seen["extra_md"] == "\n- input: 2 repeated stamps left out\n"
    cap = capsys.readouterr()
    assert cap.err == "warning: 2 repeated stamps left out\n" and cap.out == ""


def test_evaluate_says_a_report_it_cannot_write_in_one_line(monkeypatch, tmp_path):
    err = OSError(28, "No space left on device", str(tmp_path / "out" / "results.md"))
    with pytest.raises(DatasetError, match=rf"^--out {tmp_path / 'out'}: cannot write the report: No space left on "
                                           rf"device \({tmp_path / 'out' / 'results.md'}\)$"):
        _evaluate(monkeypatch, tmp_path, report_error=err)


def test_the_pair_protocol_runs_only_with_ground_truth(monkeypatch, tmp_path):
    _, seen, _ = _evaluate(monkeypatch, tmp_path, mode="offline", pairs=True)
    assert "pair_call" not in seen and seen["pairs"] is None
    (tmp_path / "2").mkdir()
    _, seen, seq = _evaluate(monkeypatch, tmp_path / "2", mode="offline", pairs=True, ground_truth="gt")
    assert seen["pair_call"] == (seq, {"sift": "sift front end"}, None, "c.yaml", False)
    assert seen["pairs"] == "pair results"


def test_evaluate_replays_at_the_bags_rate_by_default(monkeypatch, tmp_path):
    _, seen, _ = _evaluate(monkeypatch, tmp_path, rate=None)
    assert seen["live"]["rate"] == 1.0

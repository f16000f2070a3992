"""Bad input and faults through the CLI, as a new user meets them (docs/errors.md): a one-line located
error, a non-zero exit, no traceback, and nothing left behind or lost on disk."""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest
import torch
from agent_world import TINY_CONFIG, make_tiny_root, write_tiny_config

import cli
from vnla_tools.agent.checkpoint import load_checkpoint
from vnla_tools.io.atomic import temp_tag

REPO = Path(__file__).resolve().parents[1]
MP_SMALL = ["--per-house-cap", "40", "--eval-size", "10"]


@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    """(data root, tiny config file): the 4-house agent world with small AskNav files."""
    folder = tmp_path_factory.mktemp("faults")
    root = make_tiny_root(folder / "world")
    config_file = write_tiny_config(folder)
    return root.path, config_file


@pytest.fixture
def vnla(monkeypatch, capsys, tmp_path):
    """Run ``vnla ARGS`` in this process through the console entry point; (exit code, stdout, stderr)."""
    monkeypatch.chdir(tmp_path)

    def run(*args: str) -> tuple[int, str, str]:
        monkeypatch.setattr(sys, "argv", ["vnla", *map(str, args)])
        try:
            cli.main()
            code = 0
        except SystemExit as exc:
            code = exc.code if isinstance(exc.code, int) else 1
        out, err = capsys.readouterr()
        assert "Traceback" not in out + err
        return code, out, err

    return run


def files_of(folder: Path) -> dict[str, bytes]:
    return {str(p.relative_to(folder)): p.read_bytes() for p in sorted(folder.rglob("*")) if p.is_file()}


def error_line(err: str) -> str:
    lines = [line for line in err.replace("\r", "\n").splitlines() if line.startswith("vnla: error:")]
    assert len(lines) == 1, err
    return lines[0]


def copy_root(root: Path, dest: Path) -> Path:
    shutil.copytree(root, dest)
    return dest


# --- 1. the report writes into a folder of its own and removes only what it wrote --------------------


def test_report_default_folder_and_foreign_files_are_never_touched(tiny, vnla, tmp_path):
    root, config = tiny
    for split in ("test_seen", "val_seen"):
        code, _, _ = vnla(
            "evaluate",
            "--data",
            root,
            "--config",
            config,
            "--policy",
            "teacher",
            "--seeds",
            "1",
            "--split",
            split,
            "--out",
            f"runs/teacher/eval/{split}",
        )
        assert code == 0
    code, out, _ = vnla("report", "--maps", "0")
    assert code == 0 and (tmp_path / "vnla-report" / "index.md").is_file() and "vnla-report" in out
    written = json.loads((tmp_path / "vnla-report" / "report.json").read_text())
    assert written["tool"] == "vnla report" and all(len(h) == 64 for h in written["files"].values())

    shipped = tmp_path / "reports"  # e.g. a checkout's committed report: files the report did not write
    shipped.mkdir()
    (shipped / "index.md").write_text("committed")
    code, _, err = vnla("report", "--maps", "0", "--out", shipped)
    assert code == 1 and "did not write" in error_line(err) and str(shipped) in error_line(err)
    assert files_of(shipped) == {"index.md": b"committed"}

    # files of the previous report that are not written again: removed if unchanged, kept (and noted) if edited
    report = tmp_path / "vnla-report"
    edited, unchanged = sorted(name for name in written["files"] if name.startswith("metrics/"))
    (report / edited).write_text("edited by hand")
    shutil.rmtree(tmp_path / "runs" / "teacher")
    vnla(
        "evaluate",
        "--data",
        root,
        "--config",
        config,
        "--policy",
        "random-walk",
        "--seeds",
        "1",
        "--out",
        "runs/walk/eval/test_seen",
    )
    code, _, err = vnla("report", "--maps", "0")
    assert code == 0 and f"kept {edited}" in err
    assert (report / edited).read_text() == "edited by hand" and not (report / unchanged).exists()


# --- 2. unwritable outputs: checked before any work --------------------------------------------------


def _unwritable(kind: str, tmp_path: Path) -> Path:
    if kind == "proc":
        return Path("/proc/vnla-test/out")
    blocker = tmp_path / "a-file"
    blocker.write_text("x")
    return blocker / "out"


@pytest.mark.parametrize("kind", ["proc", "file-as-folder"])
@pytest.mark.parametrize("command", ["build-com", "gen-mp", "gen-tasks", "train", "evaluate", "report", "make-world"])
def test_unwritable_output_is_one_located_error(tiny, vnla, tmp_path, monkeypatch, kind, command):
    root, config = tiny
    if kind == "proc" and not Path("/proc/self").exists():
        pytest.skip("no /proc")
    out = _unwritable(kind, tmp_path)
    import vnla_tools.com.build as com_build

    monkeypatch.setattr(com_build, "read_houses", lambda *a: pytest.fail("counted before checking the output"))
    before = files_of(root)
    args = {
        "build-com": ["build-com", "--data", root, "--out", out / "com"],
        "gen-mp": ["gen-mp", "--data", root, "--out", out, *MP_SMALL],
        "gen-tasks": ["gen-tasks", "--data", root, "--out", out, "--scale", "0.01", "--workers", "1"],
        "train": ["train", "--data", root, "--config", config, "--out", out],
        "evaluate": ["evaluate", "--data", root, "--config", config, "--policy", "teacher", "--out", out],
        "report": ["report", "--runs", tmp_path, "--out", out],
        "make-world": ["make-world", "--out", out, "--houses", "2"],
    }[command]
    code, _, err = vnla(*args)
    line = error_line(err)
    assert code == 1 and "cannot write" in line and (str(out) in line or str(out.parent) in line)
    assert ("is a file, not a folder" in line) == (kind == "file-as-folder")
    assert files_of(root) == before and not out.exists()


# --- 3. unknown viewpoints in task files -------------------------------------------------------------


def _break_viewpoint(path: Path, index: int, where: str) -> None:
    items = json.loads(path.read_text())
    if where == "goal":
        items[index]["paths"][0][-1] = "0" * 32
    else:
        items[index]["paths"][0][1] = "f" * 32
    path.write_text(json.dumps(items))


@pytest.mark.parametrize(
    ("command", "split", "where"),
    [("evaluate", "test_seen", "goal"), ("train", "val_seen", "path"), ("gen-mp", "train", "goal")],
)
def test_unknown_viewpoint_names_file_task_and_field(tiny, vnla, tmp_path, command, split, where):
    root = copy_root(tiny[0], tmp_path / "root")
    config = tiny[1]
    bad = root / "asknav" / f"asknav_{split}.json"
    _break_viewpoint(bad, 1, where)
    args = {
        "evaluate": ["evaluate", "--data", root, "--config", config, "--policy", "teacher", "--out", tmp_path / "e"],
        "train": ["train", "--data", root, "--config", config, "--out", tmp_path / "r"],
        "gen-mp": ["gen-mp", "--data", root, "--type", "explicit", *MP_SMALL],
    }[command]
    code, _, err = vnla(*args)
    line = error_line(err)
    assert code == 1 and str(bad) in line and "task 1" in line and "unknown viewpoint" in line
    assert "field 'paths[0][" in line
    assert not (tmp_path / "e").exists() and not (tmp_path / "r").exists() and not (root / "mp").exists()


# --- 4 and 5. temporaries of killed writers; no empty folder after a failure ------------------------------


def _dead_pid() -> int:
    proc = subprocess.Popen(["true"])
    proc.wait()
    return proc.pid


def test_stale_temporaries_reported_then_removed_by_the_next_write(tiny, vnla, tmp_path):
    root = copy_root(tiny[0], tmp_path / "root")
    code, _, _ = vnla("gen-mp", "--data", root, "--type", "explicit", *MP_SMALL)
    assert code == 0
    folder = root / "mp" / "explicit"
    host = temp_tag().rsplit("-", 1)[0]
    stale = folder / f".asknav_train.json.{host}-{_dead_pid()}.abcd1234.tmp"
    stale.write_bytes(b"x" * 1000)
    live = folder / f".asknav_train.json.{temp_tag()}.live0000.tmp"  # this process is alive: never removed
    live.write_bytes(b"y")
    code, out, _ = vnla("validate", "--data", root)
    assert code == 1 and f"{stale.relative_to(root)}: temporary file of a killed writer" in out
    assert live.name not in out
    code, _, _ = vnla("gen-mp", "--data", root, "--type", "explicit", *MP_SMALL)
    assert code == 0 and not stale.exists() and live.exists()


def test_failed_gen_mp_leaves_no_folder(tiny, vnla, tmp_path):
    root = copy_root(tiny[0], tmp_path / "root")
    shutil.rmtree(root / "asknav")
    code, _, err = vnla("gen-mp", "--data", root, "--type", "implicit", *MP_SMALL)
    assert code == 1 and "run `vnla gen-tasks" in error_line(err)
    assert not (root / "mp").exists()


# --- 6. a read-only data root: every writer has its own output location ------------------------------------


def test_outputs_outside_the_data_root(tiny, vnla, tmp_path):
    root, config = tiny
    before = files_of(root)
    work = tmp_path / "work"
    assert (
        vnla(
            "gen-tasks",
            "--data",
            root,
            "--out",
            work,
            "--kinds",
            "asknav",
            "--sizes",
            "train=12,val_seen=4,val_unseen=4,test_seen=4,test_unseen=4",
            "--workers",
            "1",
        )[0]
        == 0
    )
    assert (
        vnla("gen-mp", "--data", root, "--sources", work, "--type", "explicit", "--out", work / "explicit", *MP_SMALL)[
            0
        ]
        == 0
    )
    mp_config = tmp_path / "mp.json"
    mp_config.write_text(json.dumps({**TINY_CONFIG, "base": "cpu_mp_explicit", "n_iters": 1, "log_every": 1}))
    code, out, _ = vnla(
        "train", "--data", root, "--config", mp_config, "--tasks", work / "explicit", "--out", tmp_path / "run"
    )
    assert code == 0 and "%" in out
    recorded = json.loads((tmp_path / "run" / "manifest.json").read_text())["data"]["task_files"]
    assert all(str(work / "explicit") in f["path"] for f in recorded.values())
    assert files_of(root) == before  # nothing written into the data root


# --- 7. multi-priority tasks evaluated without --config ----------------------------------------------------


def test_evaluate_infers_the_config_from_a_multi_priority_file(tiny, vnla, tmp_path):
    root, _ = tiny
    work = tmp_path / "mp"
    assert vnla("gen-mp", "--data", root, "--type", "explicit", "--out", work, *MP_SMALL)[0] == 0
    code, out, err = vnla(
        "evaluate",
        "--data",
        root,
        "--tasks",
        work / "asknav_test_seen.json",
        "--policy",
        "teacher",
        "--seeds",
        "1",
        "--out",
        tmp_path / "e",
    )
    assert code == 0 and "using config cpu_mp_explicit (episode length 60)" in err
    assert "task_success_rate 100.0 %" in out and " m," in out
    assert json.loads((tmp_path / "e" / "metrics.json").read_text())["task_success_rate"] == 1.0


# --- 8. SIGINT / SIGTERM in train -----------------------------------------------------------------------


def test_sigterm_and_a_second_sigint_are_handled():
    from vnla_tools.agent.interrupt import stop_on_signals

    before = signal.getsignal(signal.SIGINT)
    with stop_on_signals() as stop:
        assert not stop
        os.kill(os.getpid(), signal.SIGTERM)
        assert stop and stop.signal_name == "SIGTERM"
        with pytest.raises(KeyboardInterrupt):  # a second Ctrl-C stops at once
            os.kill(os.getpid(), signal.SIGINT)
    assert signal.getsignal(signal.SIGINT) is before


def test_sigint_saves_a_checkpoint_and_resume_matches_a_straight_run(tiny, tmp_path):
    sig = signal.SIGINT
    root, config = tiny
    base = [sys.executable, "-m", "cli", "train", "--data", str(root), "--config", str(config)]
    straight = subprocess.run(
        base + ["--out", str(tmp_path / "a"), "--iters", "6"], cwd=REPO, capture_output=True, text=True
    )
    assert straight.returncode == 0, straight.stderr[-2000:]
    run = tmp_path / "b"
    proc = subprocess.Popen(
        base + ["--out", str(run), "--iters", "6"], cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True
    )
    seen: list[str] = []
    reader = threading.Thread(target=lambda: seen.extend(iter(lambda: proc.stderr.read(1), "")), daemon=True)
    reader.start()
    deadline = time.time() + 120
    while "1/6" not in "".join(seen) and proc.poll() is None and time.time() < deadline:
        time.sleep(0.02)
    proc.send_signal(sig)
    proc.wait(timeout=120)
    reader.join(timeout=5)
    err = "".join(seen)
    state = load_checkpoint(run / "checkpoints" / "last.pt")
    if proc.returncode == 0:  # the run ended before the signal arrived
        pytest.skip("training finished before the signal")
    assert proc.returncode == 130 and "Traceback" not in err
    assert f"checkpoint saved to {run / 'checkpoints' / 'last.pt'}" in err and "--resume" in err
    assert 1 <= state["iteration"] < 6 and not state.get("finished")
    resumed = subprocess.run(base + ["--out", str(run), "--resume"], cwd=REPO, capture_output=True, text=True)
    assert resumed.returncode == 0, resumed.stderr[-2000:]
    a = load_checkpoint(tmp_path / "a" / "checkpoints" / "last.pt")["model"]
    b = load_checkpoint(run / "checkpoints" / "last.pt")["model"]
    assert all(torch.equal(a[k], b[k]) for k in a)

    def rows(folder: Path) -> list[list[str]]:
        lines = (folder / "metrics.csv").read_text().splitlines()
        return [line.split(",")[:1] + line.split(",")[2:] for line in lines]  # elapsed_s differs

    assert rows(tmp_path / "a") == rows(run)


# --- 9. messages -------------------------------------------------------------------------------------------


def test_validate_empty_root_reports_once(vnla, tmp_path):
    (tmp_path / "empty").mkdir()
    code, out, _ = vnla("validate", "--data", tmp_path / "empty")
    assert code == 1 and out.count("no connectivity folder") == 1


def test_json_error_in_a_one_line_file_names_the_column(tiny, vnla, tmp_path):
    root = copy_root(tiny[0], tmp_path / "root")
    path = root / "asknav" / "asknav_test_seen.json"
    text = json.dumps(json.loads(path.read_text()))
    at = text.index('"scan": ', 200)
    path.write_text(text[:at] + "@" + text[at:])
    code, _, err = vnla("evaluate", "--data", root, "--config", tiny[1], "--policy", "teacher", "--out", tmp_path / "e")
    assert code == 1 and f"{path}:1:{at + 1}: invalid JSON" in error_line(err)


def test_com_config_without_com_file_says_to_build_it(tiny, vnla, tmp_path):
    config = tmp_path / "com.json"
    config.write_text(json.dumps({**TINY_CONFIG, "base": "cpu_com"}))
    code, _, err = vnla("train", "--data", tiny[0], "--config", config, "--out", tmp_path / "r")
    line = error_line(err)
    assert code == 1 and "vnla build-com --variant com --norm pmi" in line and "com_pmi.pt" in line
    assert not (tmp_path / "r").exists()


def test_help_lists_every_config_and_the_defaults(vnla):
    from vnla_tools.agent.config import config_names

    code, out, _ = vnla("train", "--help")
    flat = " ".join(out.split())
    assert code == 0 and all(name in flat for name in config_names())
    assert "cpu_default 1500" in flat and "cpu_default 1]" in flat
    code, _, err = vnla("evaluate", "--split", "tset_seen")
    assert code == 2 and "'tset_seen' is not one of" in err


# --- 10. compact task files ---------------------------------------------------------------------------------


def test_gzip_task_files_are_read_everywhere_and_deterministic(tiny, vnla, tmp_path):
    root = copy_root(tiny[0], tmp_path / "root")
    assert vnla("gen-mp", "--data", root, "--type", "explicit", *MP_SMALL)[0] == 0
    plain = files_of(root / "mp" / "explicit")
    assert vnla("gen-mp", "--data", root, "--type", "explicit", "--compress", *MP_SMALL)[0] == 0
    packed = files_of(root / "mp" / "explicit")
    assert sorted(packed) == sorted(n + ".gz" if n.startswith("asknav_") else n for n in plain)
    import gzip

    assert gzip.decompress(packed["asknav_train.json.gz"]) == plain["asknav_train.json"]
    assert sum(map(len, packed.values())) < sum(map(len, plain.values())) / 4
    assert vnla("gen-mp", "--data", root, "--type", "explicit", "--compress", *MP_SMALL)[0] == 0
    assert files_of(root / "mp" / "explicit") == packed  # same seed, same bytes
    code, out, _ = vnla("validate", "--data", root)
    assert code == 0, out
    code, out, _ = vnla(
        "evaluate",
        "--data",
        root,
        "--tasks",
        root / "mp" / "explicit" / "asknav_test_seen.json.gz",
        "--policy",
        "teacher",
        "--seeds",
        "1",
        "--out",
        tmp_path / "e",
    )
    assert code == 0 and "task_success_rate 100.0 %" in out

"""check-sim: replaying golden-format recordings, per-field agreement, exit status, bad files."""

from __future__ import annotations

import json

import pytest
from click.testing import CliRunner
from nav_helpers import GOLDEN_TEACHER, GOLDEN_TRACES, read_jsonl

from cli import vnla
from vnla_tools.errors import DataError
from vnla_tools.io.dataroot import DataRoot
from vnla_tools.nav.replay import check_recordings


def write(path, records):
    path.write_text("".join(json.dumps(r) + "\n" for r in records))
    return path


@pytest.fixture(scope="module")
def sample(golden_dir):
    return read_jsonl(golden_dir / GOLDEN_TRACES)[::25], read_jsonl(golden_dir / GOLDEN_TEACHER)[::25]


def test_mixed_file_agrees_and_exits_zero(tmp_path, sample, real_root):
    path = write(tmp_path / "mixed.jsonl", sample[0] + sample[1])
    result = CliRunner().invoke(vnla, ["check-sim", str(path), "--data", str(real_root)])
    assert result.exit_code == 0, result.output
    assert "8 simulator traces, 8 teacher trajectories" in result.output
    assert "full agreement" in result.output and "MISMATCH" not in result.output


def test_disagreements_are_reported_per_field(tmp_path, sample, real_root):
    traces, teacher = json.loads(json.dumps(sample[0][:2])), json.loads(json.dumps(sample[1][:2]))
    state = traces[0]["steps"][5]["state"]
    state["heading"] += 0.01
    traces[1]["initial_state"]["navigable"].append(["ffff", 0.1, 0.0, 1.0])
    teacher[0]["actions"][0] = [0, 0, 1]
    report = check_recordings(write(tmp_path / "bad.jsonl", traces + teacher), DataRoot(real_root))
    assert not report.ok
    bad = {name for name, f in report.fields.items() if not f.ok}
    assert bad == {"heading", "navigable ids (ordered)", "teacher action", "teacher actions (episode)"}
    assert report.fields["heading"].agree == report.fields["heading"].total - 1
    assert report.fields["heading"].max_error == pytest.approx(0.01, abs=1e-4)
    result = CliRunner().invoke(vnla, ["check-sim", str(tmp_path / "bad.jsonl"), "--data", str(real_root)])
    assert result.exit_code == 1 and "MISMATCH" in result.output


def test_bad_files_name_the_line(tmp_path, sample, real_root):
    root = DataRoot(real_root)
    good = json.dumps(sample[1][0])
    (tmp_path / "a.jsonl").write_text(good + "\n{not json\n")
    with pytest.raises(DataError, match=r"a\.jsonl:2"):
        check_recordings(tmp_path / "a.jsonl", root)
    rec = dict(sample[1][0])
    del rec["viewpoints"]
    with pytest.raises(DataError, match=r"b\.jsonl:1.*'viewpoints'"):
        check_recordings(write(tmp_path / "b.jsonl", [rec]), root)
    rec = dict(sample[0][0], start_viewpoint="nope")
    with pytest.raises(DataError, match=r"c\.jsonl:1.*unknown viewpoint"):
        check_recordings(write(tmp_path / "c.jsonl", [rec]), root)
    with pytest.raises(DataError, match="neither"):
        check_recordings(write(tmp_path / "d.jsonl", [{"scan": "x"}]), root)

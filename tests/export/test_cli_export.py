"""``survive-py export``: writes the MCAP, and every mistake is one line and a non-zero exit."""

from __future__ import annotations

import csv

from click.testing import CliRunner
from mcap.reader import make_reader

from survive_py.cli import main
from tests.conftest import REPO

CAPTURE = REPO / "captures" / "scenes" / "lh2-static.pcap.gz"


def _poses(tmp_path):
    out = tmp_path / "poses.csv"
    res = CliRunner().invoke(main, ["track", str(CAPTURE), "-o", str(out)])
    assert res.exit_code == 0, res.output
    return out


def test_export_writes_one_tf_message_per_pose_and_says_how_many(tmp_path):
    poses = _poses(tmp_path)
    n = sum(1 for r in csv.DictReader(poses.open()) if r["x"] != "")
    out = tmp_path / "out.mcap"
    res = CliRunner().invoke(main, ["export", str(poses), "-o", str(out), "--pose-topics"])
    assert res.exit_code == 0, res.output
    with out.open("rb") as f:
        s = make_reader(f).get_summary()
    counts = {c.topic: s.statistics.channel_message_counts[c.id] for c in s.channels.values()}
    assert counts == {"/tf": n, "/survive/T20/pose": n}
    assert f"{2 * n} messages (T20={n} poses" in res.output


def test_export_mistakes_are_one_line(tmp_path):
    poses = _poses(tmp_path)
    not_poses = tmp_path / "x.csv"
    not_poses.write_text("a,b\n1,2\n")
    cases = [
        (["export", str(tmp_path / "missing.csv"), "-o", str(tmp_path / "o.mcap")], "no such file"),
        (["export", str(not_poses), "-o", str(tmp_path / "o.mcap")], "not a survive-py pose file"),
        (["export", str(poses), "-o", str(tmp_path / "nodir" / "o.mcap")], "does not exist"),
        (["export", str(poses), "-o", str(tmp_path / "o.mcap"), "--world-frame", "/world"], "leading '/'"),
        (["export", str(CAPTURE), "-o", str(tmp_path / "o.mcap")], "not a survive-py pose file"),
    ]
    for args, words in cases:
        res = CliRunner().invoke(main, args)
        assert res.exit_code != 0, args
        assert words in res.output, res.output
        assert "Traceback" not in res.output and isinstance(res.exception, SystemExit)
        assert len(res.output.strip().splitlines()) == 1, res.output

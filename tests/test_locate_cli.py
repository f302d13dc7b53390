"""``workbench locate`` and ``workbench evaluate`` from the command line."""

import json
import subprocess
import sys


def wb(*args, check=True):
    r = subprocess.run([sys.executable, "-m", "workbench", *args], capture_output=True, text=True)
    if check and r.returncode != 0:
        raise AssertionError(r.stderr)
    return r


def test_locate_json_lines_and_summary(tmp_path):
    rec = tmp_path / "c.usig"
    wb("simulate", "dijk2003-office", "--rx", "2.6", "1.7", "1.27", "--frames", "2", "--seed", "1",
       "-o", str(rec))
    # a little garbage between frames: skipped and counted, the run goes on
    data = rec.read_bytes()
    (tmp_path / "g.usig").write_bytes(b"\x01\x02garbage\x00" + data)
    lines = wb("locate", "dijk2003-office", str(tmp_path / "g.usig"), "--json").stdout.splitlines()
    rows = [json.loads(line) for line in lines]
    assert [r["seq"] for r in rows[:-1]] == [0, 1]
    for r in rows[:-1]:
        assert set(r) >= {"seq", "status", "position_m", "alternatives", "los_distance_m", "match",
                          "candidates", "truth_m", "error_m", "elapsed_ms"}
        assert r["status"] == "ok" and r["truth_m"] == [2.6, 1.7, 1.27] and r["error_m"] < 0.05
    summ = rows[-1]["summary"]
    assert summ["frames"] == 2 and summ["located"] == 2 and summ["skipped_bytes"] > 0


def test_locate_table_and_bad_options(tmp_path):
    rec = tmp_path / "c.usig"
    wb("simulate", "dijk2003-office", "--rx", "1.5", "3.0", "1.2", "--seed", "2", "-o", str(rec))
    out = wb("locate", "dijk2003-office", str(rec), "--metric", "ncc", "--grid-m", "0.08").stdout
    assert "summary:" in out and " ok " in out
    r = wb("locate", "dijk2003-office", str(rec), "--window-m", "5", "2", check=False)
    assert r.returncode != 0 and len(r.stderr.strip().splitlines()) == 1


def test_evaluate_writes_both_figures(tmp_path):
    stem = tmp_path / "ev"
    out = wb("evaluate", "dijk2003-office", "--positions", "3", "--seed", "4", "--figures", str(stem),
             "--perturb", "temperature_c=1.5", "--json").stdout
    s = json.loads(out.splitlines()[-1])
    assert s["summary"]["captures"] == 3
    for suffix in ("-topview.png", "-errors.png"):
        png = tmp_path / f"ev{suffix}"
        assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    r = wb("evaluate", "dijk2003-office", "--perturb", "colour=3", check=False)
    assert r.returncode != 0 and "colour" in r.stderr


def test_locate_options_before_the_recording(tmp_path):
    # argparse matched the optional recording (empty) with SCENE and then rejected the file
    # given after an option: "unrecognized arguments: c.usig"
    rec = tmp_path / "c.usig"
    wb("simulate", "dijk2003-office", "--rx", "2.6", "1.7", "1.27", "--seed", "1", "-o", str(rec))
    rows = [json.loads(x) for x in wb("locate", "dijk2003-office", "--json", str(rec)).stdout.splitlines()]
    assert rows[-1]["summary"]["located"] == 1 and rows[0]["status"] == "ok"
    r = wb("locate", "dijk2003-office", "--json", str(rec), "extra.usig", check=False)
    assert r.returncode == 2 and "unrecognized arguments: extra.usig" in r.stderr

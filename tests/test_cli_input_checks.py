"""Regression tests of the session 37 review of the command line, one per defect, named after it: each
failed before its fix. Episodes are rule-policy ones of 0.2 s, so the file stays fast."""

from __future__ import annotations

import json
import re
import struct
import zipfile
from pathlib import Path

import numpy as np
import pytest

from irpred.cli import main

# one short episode of a rule policy (no network, no lattice): about a second
QUICK = ["--episodes", "1", "--seed", "3", "--max-duration", "0.2", "--quiet"]


def _drive_idm(out: Path, *extra: str) -> None:
    assert main(["drive", "--planner", "idm", *QUICK, "--json", str(out), *extra]) == 0


def _with_config(path: Path, **changes: object) -> None:
    data = json.loads(path.read_text())
    data["config"].update(changes)
    path.write_text(json.dumps(data))


# ----------------------------------------------------------------------- 1: the checkpoint digest


def test_a_rule_policy_run_resumed_or_merged_keeps_the_files_checkpoint_digest(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """Resuming or merging with idm / yield dropped ``checkpoint_sha256``, so a later irpred-* run with a
    checkpoint retrained at the same path joined the file: two models under one config."""
    from irpred.planning.evaluate import joined_config

    digest = "0" * 64  # not the reference's: an irpred-risk run of the reference is another setting
    a = tmp_path / "a.json"
    _drive_idm(a)
    _with_config(a, checkpoint_sha256=digest)  # as a file with irpred-* episodes records it
    assert main(["drive", "--planner", "yield", *QUICK, "--json", str(a)]) == 0  # resumed by a rule policy
    assert json.loads(a.read_text())["config"]["checkpoint_sha256"] == digest
    written = a.read_bytes()
    capsys.readouterr()
    assert main(["drive", "--planner", "irpred-risk", *QUICK, "--lattice", "small", "--json", str(a)]) == 2
    assert "checkpoint_sha256" in capsys.readouterr().err and a.read_bytes() == written  # refused before driving
    # merged: the rule policies' file first (no digest), then two files of two digests
    idm, b = tmp_path / "idm.json", tmp_path / "b.json"
    _drive_idm(idm, "--seed", "4")
    data = json.loads(written)
    data["config"]["checkpoint_sha256"] = "1" * 64
    for ep in data["episodes"]:
        ep["seed"] += 10
    b.write_text(json.dumps(data))
    capsys.readouterr()
    assert main(["drive", "--merge", str(idm), str(a), str(b), "--json", str(tmp_path / "m.json")]) == 2
    assert f'checkpoint_sha256: "{digest}" -> "{"1" * 64}"' in capsys.readouterr().err
    assert not (tmp_path / "m.json").exists()
    assert main(["drive", "--merge", str(idm), str(a), "--json", str(tmp_path / "m.json")]) == 0
    assert json.loads((tmp_path / "m.json").read_text())["config"]["checkpoint_sha256"] == digest
    # a run without an irpred-* planner records none, as before; a file without one keeps the other's
    assert "checkpoint_sha256" not in json.loads(idm.read_text())["config"]
    assert joined_config({"checkpoint_sha256": digest}, {})["checkpoint_sha256"] == digest
    assert joined_config({"checkpoint_sha256": digest}, {"checkpoint_sha256": None})["checkpoint_sha256"] == digest
    assert "checkpoint_sha256" not in joined_config({}, {})


# ----------------------------------------------------------------------- 2 and 4: --merge's --json


def test_merge_does_not_overwrite_an_existing_file_whose_episodes_it_would_lose(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    s0, other = tmp_path / "s0.json", tmp_path / "other.json"
    _drive_idm(s0)
    _drive_idm(other, "--seed", "9")
    kept = other.read_bytes()
    capsys.readouterr()
    assert main(["drive", "--merge", str(s0), "--json", str(other)]) == 2
    err = capsys.readouterr().err
    assert f"--json {other}: exists and holds 1 episode(s) the merged files do not" in err, err
    assert other.read_bytes() == kept
    notes = tmp_path / "notes.txt"
    notes.write_text("mine")
    assert main(["drive", "--merge", str(s0), "--json", str(notes)]) == 2
    assert f"--json {notes}: exists and is not a results file" in capsys.readouterr().err
    assert notes.read_text() == "mine"
    # written over where nothing is lost: the file an earlier merge of the same shards wrote (a rerun of
    # benches/closed_loop.sh), or one of the inputs
    joined = tmp_path / "joined.json"
    assert main(["drive", "--merge", str(s0), str(other), "--json", str(joined)]) == 0
    assert main(["drive", "--merge", str(s0), str(other), "--json", str(joined)]) == 0
    assert main(["drive", "--merge", str(s0), str(other), "--json", str(other)]) == 0
    assert sorted(e["seed"] for e in json.loads(other.read_text())["episodes"]) == [3, 9]


def test_merge_checks_its_json_destination_and_leaves_no_temporary_file(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    from irpred.planning.evaluate import write_results

    s0 = tmp_path / "s0.json"
    _drive_idm(s0)
    (tmp_path / "adir").mkdir()
    (tmp_path / "afile").write_text("x")
    capsys.readouterr()
    for dest, says in ((tmp_path / "adir", "adir is a folder, not a file"),
                       (tmp_path / "afile" / "m.json", "afile is a file, not a folder")):
        assert main(["drive", "--merge", str(s0), "--json", str(dest)]) == 2
        err = capsys.readouterr().err
        assert "--json: " in err and says in err, err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["adir", "afile", "s0.json"]
    with pytest.raises(OSError):
        write_results(tmp_path / "adir", {}, [])
    assert not [p.name for p in tmp_path.iterdir() if p.name.endswith(".tmp")]  # no temporary file left


# ----------------------------------------------------------------------- 3: an empty shard


def test_an_empty_shard_writes_a_results_file_that_merges(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """``--shard 1/2`` of one episode printed "wrote FILE" and wrote nothing: the merge of every shard's
    file then failed ("no such file")."""
    s0, s1 = tmp_path / "s0.json", tmp_path / "s1.json"
    assert main(["drive", "--planner", "idm", *QUICK, "--shard", "1/2", "--json", str(s1),
                 "--out-dir", str(tmp_path / "t1")]) == 0
    assert f"wrote {s1}" in capsys.readouterr().out
    data = json.loads(s1.read_text())
    assert data["episodes"] == [] and data["summary"] == {} and data["config"]["shard"] == "1/2"
    assert main(["drive", "--planner", "idm", *QUICK, "--shard", "0/2", "--json", str(s0)]) == 0
    merged = tmp_path / "m.json"
    assert main(["drive", "--merge", str(s0), str(s1), "--json", str(merged)]) == 0
    assert [e["seed"] for e in json.loads(merged.read_text())["episodes"]] == [3]
    assert main(["drive", "--merge", str(s1), "--json", str(tmp_path / "e.json")]) == 0  # the empty one alone


# ----------------------------------------------------------------------- 5: folders under a file


def test_output_paths_under_a_file_are_usage_errors_before_any_work(tmp_path: Path,
                                                                   capsys: pytest.CaptureFixture[str]) -> None:
    afile = tmp_path / "afile"
    afile.write_text("x")
    cache = tmp_path / "cache"  # what train and report check of a cache before their own output
    cache.mkdir()
    (cache / "index.json").write_text("{}")
    cases = [
        (["drive", "--planner", "idm", *QUICK, "--json", str(tmp_path / "r.json"), "--out-dir", str(afile / "sub")],
         "--out-dir: "),
        (["demo", "--out-dir", str(afile), "--max-duration", "0.2"], "--out-dir: "),
        (["demo", "--out-dir", str(afile / "sub"), "--max-duration", "0.2"], "--out-dir: "),
        (["demo", "--static", "--out", str(afile / "s.png")], "--out: "),
        (["calibrate", "--checkpoint", str(tmp_path / "none"), "--out", str(afile / "c.safetensors")], "--out: "),
        (["train", "--config", "smoke", "--data", str(cache), "--out", str(afile / "run")], "--out: "),
        (["report", "--data", str(cache), "--out", str(afile / "rep"), "--models", "cv"], "--out: "),
        (["data", "generate", "highway", "--episodes", "1", "--out", str(afile / "sub"), "--quiet"], "--out: "),
        (["data", "generate", "benchmark", "--scale", "0.01", "--out", str(afile / "sub"), "--quiet"], "--out: "),
        (["data", "convert", "deepaccident", str(tmp_path / "none"), "--out", str(afile / "sub")], "--out: "),
        (["data", "show", str(cache), "--index", "0", "--out", str(afile / "s.png")], "--out: "),
    ]
    for argv, option in cases:
        capsys.readouterr()
        assert main(argv) == 2, argv
        err = capsys.readouterr().err
        assert f"{option}" in err and "afile is a file, not a folder" in err and "Errno" not in err, (argv, err)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["afile", "cache"]  # nothing driven, nothing written


# ----------------------------------------------------------------------- 6: report --heldout


def test_report_checks_heldout_before_training_and_names_it(tmp_path: Path, capsys: pytest.CaptureFixture[str],
                                                           monkeypatch: pytest.MonkeyPatch) -> None:
    import irpred.report.run as report_run

    def no_training(*args: object, **kwargs: object) -> dict[str, float]:
        raise AssertionError("trained before --heldout was checked")

    monkeypatch.setattr(report_run, "train_rows", no_training)
    cache = tmp_path / "cache"
    cache.mkdir()
    (cache / "index.json").write_text("{}")
    missing = tmp_path / "nosuch"
    assert main(["report", "--data", str(cache), "--out", str(tmp_path / "rep"), "--models", "ablation-A",
                 "--heldout", str(missing), "--no-progress"]) == 2
    assert f"--heldout {missing}: no such folder" in capsys.readouterr().err


# ----------------------------------------------------------------------- 7: --seed and --threads


@pytest.mark.parametrize(("argv", "says"), [
    (["drive", "--seed", "-1"], "argument --seed: must be >= 0, got -1"),
    (["demo", "--seed", "-1"], "argument --seed: must be >= 0, got -1"),
    (["drive", "--threads", "1000"], "argument --threads: must be <= 256"),
    (["demo", "--threads", "257"], "argument --threads: must be <= 256"),
])
def test_a_negative_seed_or_too_many_threads_is_refused_before_driving(
        argv: list[str], says: str, capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as info:
        main(argv)
    assert info.value.code == 2 and says in capsys.readouterr().err


# ----------------------------------------------------------------------- 8: one file for two options


def test_two_destinations_naming_one_file_are_refused(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "r.json"
    (tmp_path / "link.json").symlink_to(out)
    base = ["drive", "--planner", "idm", *QUICK, "--json", str(out)]
    for extra, first, second in (
            (["--trace", str(out)], "--json", "--trace"),
            (["--trace", str(tmp_path / "sub" / ".." / "r.json")], "--json", "--trace"),
            (["--trace", str(tmp_path / "link.json")], "--json", "--trace"),
            (["--video", str(tmp_path / "r.json.gif"), "--json", str(tmp_path / "r.json.gif")], "--json", "--video"),
            (["--out-dir", str(tmp_path), "--json", str(tmp_path / "table.md")], "--json", "--out-dir")):
        capsys.readouterr()
        assert main(base + extra) == 2, extra
        err = capsys.readouterr().err
        assert f"{first} " in err and f" and {second} " in err and "are the same file" in err, (extra, err)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["link.json"]


# ----------------------------------------------------------------------- 9: demo --config desired_speed


def test_demo_config_setting_desired_speed_is_refused_naming_the_file(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    cfg = tmp_path / "risk.yaml"
    cfg.write_text("desired_speed: 3\n")
    assert main(["demo", "--config", str(cfg), "--out-dir", str(tmp_path / "out"), "--max-duration", "0.2",
                 "--no-video"]) == 2
    err = capsys.readouterr().err
    assert f"{cfg}: desired_speed: the drive configuration sets it" in err and "multiple values" not in err, err
    assert not (tmp_path / "out").exists()


# ----------------------------------------------------------------------- 10: values of an options file


def test_options_file_values_checked_after_parsing_name_the_file(tmp_path: Path,
                                                                 capsys: pytest.CaptureFixture[str]) -> None:
    def fails(text: str, *argv: str) -> str:
        f = tmp_path / "c.yaml"
        f.write_text(text)
        capsys.readouterr()
        assert main(["drive", "--config", str(f), *argv]) == 2
        return capsys.readouterr().err

    f = tmp_path / "c.yaml"
    assert f"--config {f}: --cv-hedge must lie in [0, 1), got 1.5" in fails("cv-hedge: 1.5\n")
    assert f"--config {f}: --episodes must be >= 1, got 0" in fails("episodes: 0\n")
    assert f"--config {f}: --risk: " in fails("planner: idm\nrisk: {w_jerk: -1}\n")
    assert f"--config {f}: --risk: unknown RiskConfig field 'bogus'" in fails("risk: {bogus: 1}\n")
    # the command line's own bad values are the command line's
    err = fails("planner: idm\nrisk: {w_jerk: 0.1}\n", "--risk", "w_jerk=-2")
    assert "--config" not in err and "--risk: " in err and "-2" in err, err
    err = fails("planner: idm\n", "--cv-hedge", "1.5")
    assert "--config" not in err and "--cv-hedge must lie in [0, 1), got 1.5" in err, err


# ----------------------------------------------------------------------- 11: --planner with --compare


def test_planner_with_compare_is_refused_and_the_command_line_wins_over_the_file(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["drive", "--planner", "idm", "--compare", "idm,yield", *QUICK]) == 2
    assert "--planner idm and --compare idm,yield: give one" in capsys.readouterr().err
    both = tmp_path / "both.yaml"
    both.write_text("planner: idm\ncompare: [idm, yield]\n")
    assert main(["drive", "--config", str(both), *QUICK]) == 2
    assert f"--config {both}: --planner idm and --compare idm,yield: give one" in capsys.readouterr().err
    compare = tmp_path / "compare.yaml"
    compare.write_text("compare: [idm, cv-risk]\n")
    out = tmp_path / "a.json"
    assert main(["drive", "--config", str(compare), "--planner", "yield", *QUICK, "--json", str(out)]) == 0
    assert json.loads(out.read_text())["config"]["planners"] == ["yield"]
    planner = tmp_path / "planner.yaml"
    planner.write_text("planner: cv-risk\n")
    out = tmp_path / "b.json"
    assert main(["drive", "--config", str(planner), "--compare", "idm,yield", *QUICK, "--json", str(out)]) == 0
    assert json.loads(out.read_text())["config"]["planners"] == ["idm", "yield"]


# ----------------------------------------------------------------------- 12: a corrupt shard


def test_a_shard_with_a_damaged_deflate_stream_is_a_shard_error_naming_it(tmp_path: Path) -> None:
    """A zip whose directory is intact but whose compressed data is not gave zlib's bare "Error -3 while
    decompressing data", naming no file (``irpred data show``, exit 1)."""
    from irpred.data.shards import ShardError, load_shard

    path = tmp_path / "shard_00000.npz"
    np.savez_compressed(path, a=np.arange(1000))
    with zipfile.ZipFile(path) as z:
        offset = z.getinfo("a.npy").header_offset
    data = bytearray(path.read_bytes())
    name_len, extra_len = struct.unpack("<HH", data[offset + 26:offset + 30])
    data[offset + 30 + name_len + extra_len] = 0xFF  # a deflate block of the reserved type 3
    path.write_bytes(bytes(data))
    with pytest.raises(ShardError, match=f"^{re.escape(str(path))}: cannot read shard: .*decompressing"):
        load_shard(path)


def test_results_files_are_fsynced_before_they_replace_the_old_one(tmp_path: Path,
                                                                  monkeypatch: pytest.MonkeyPatch) -> None:
    """Session 37: write_results renamed an unflushed temporary file into place (a power cut right after
    could leave an empty results file); it now goes through irpred._atomic.atomic_write, as checkpoints do."""
    import irpred._atomic as atomic
    from irpred.planning.evaluate import write_results

    synced: list[int] = []
    real_fsync = atomic.os.fsync
    monkeypatch.setattr(atomic.os, "fsync", lambda fd: (synced.append(fd), real_fsync(fd))[1])
    write_results(tmp_path / "r.json", {}, [])
    assert len(synced) == 1 and json.loads((tmp_path / "r.json").read_text())["episodes"] == []
    assert [p.name for p in tmp_path.iterdir()] == ["r.json"]

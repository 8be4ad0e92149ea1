"""Regression tests of the session 39 review of the command line, one per defect, named after it: each
failed before its fix. Episodes are rule-policy ones of 0.2 s, so the file stays fast."""

from __future__ import annotations

import sys
from pathlib import Path

import pytest

from irpred.cli import main

# one short episode of a rule policy (no network, no lattice): about a second
QUICK = ["--episodes", "1", "--seed", "3", "--max-duration", "0.2", "--quiet"]

# a place where no file can be created, for root too (the process file system)
UNWRITABLE = Path("/proc/irpred-session-39")


# ----------------------------------------------------------------------- 1: unwritable destinations


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="needs /proc")
def test_session_39_unwritable_destinations_are_usage_errors_before_any_work(
        tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch) -> None:
    """An output in a place where nothing can be created was found only when it was written: after the
    episodes (``drive --compare ... --out-dir`` without ``--json`` lost them all; ``--trace`` and
    ``--video`` after the first), after the evaluation (``evaluate --json``), as a bare "[Errno 2]" (exit
    2) or "[Errno 13]" (exit 1) that named no option. Now exit 2 naming the option, before any work."""
    def no_episodes(*args: object, **kwargs: object) -> None:
        raise AssertionError("an episode was driven")

    monkeypatch.setattr("irpred.planning.highway.run_episode", no_episodes)
    drive = ["drive", "--compare", "idm,yield", *QUICK]
    cases = [
        ([*drive, "--out-dir", str(UNWRITABLE / "cmp")], "--out-dir"),
        ([*drive, "--json", str(UNWRITABLE / "r.json")], "--json"),
        ([*drive, "--trace", str(UNWRITABLE / "t.jsonl")], "--trace"),
        ([*drive, "--video", str(UNWRITABLE / "{planner}_{seed}.gif")], "--video"),
        (["evaluate", "--checkpoint", "reference", "--json", str(UNWRITABLE / "m.json")], "--json"),
        (["demo", "--static", "--out", str(UNWRITABLE / "s.png")], "--out"),
        (["demo", "--out-dir", str(UNWRITABLE), "--max-duration", "0.2"], "--out-dir"),
        (["data", "generate", "highway", "--episodes", "1", "--out", str(UNWRITABLE / "c"), "--quiet"], "--out"),
    ]
    for argv, option in cases:
        capsys.readouterr()
        assert main(argv) == 2, argv
        captured = capsys.readouterr()
        assert f"error: {option}: " in captured.err and "cannot write in /proc" in captured.err, (argv, captured.err)
        assert "Errno" not in captured.err and "| planner |" not in captured.out, (argv, captured)


def test_session_39_a_writable_destination_leaves_nothing_behind(tmp_path: Path) -> None:
    """The probe of a destination's folder creates no visible file there and no missing folder."""
    from irpred._argtypes import check_output_file, check_output_folder

    check_output_file(tmp_path / "new" / "deeper" / "r.json", "--json")
    check_output_folder(tmp_path / "out", "--out-dir")
    check_output_folder(tmp_path, "--out-dir")
    assert list(tmp_path.iterdir()) == []


# ----------------------------------------------------------------------- 2: one option twice in --config


@pytest.mark.parametrize("content", [
    "max-duration: 0.2\nmax_duration: 5\n",
    '{"gif": "TMP/a.gif", "video": "TMP/b.gif"}\n',
    "max_duration = 0.2\nmax-duration = 5\n",
])
def test_session_39_an_options_file_setting_one_option_twice_is_refused(
        tmp_path: Path, capsys: pytest.CaptureFixture[str], content: str) -> None:
    """``max-duration: 0.2`` and ``max_duration: 5`` (or ``video`` and its alias ``gif``) in one
    ``--config`` file: the last one was driven with, without a word. Exit 2 naming the file and both keys."""
    suffix = ".json" if content.startswith("{") else ".toml" if " = " in content else ".yaml"
    options = tmp_path / f"options{suffix}"
    options.write_text(content.replace("TMP", tmp_path.as_posix()))
    out = tmp_path / "r.json"
    assert main(["drive", "--planner", "idm", "--episodes", "1", "--quiet", "--config", str(options),
                 "--json", str(out)]) == 2
    err = capsys.readouterr().err
    assert f"--config {options}: " in err and "both set --" in err and "give one" in err, err
    assert sorted(p.name for p in tmp_path.iterdir()) == [options.name]


# ----------------------------------------------------------------------- 3: Ctrl-C while starting


def test_session_39_ctrl_c_while_the_parser_is_built_is_exit_130_without_traceback(
        monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]) -> None:
    """``build_parser`` imports every command family (about half a second): a Ctrl-C then escaped
    ``main`` as a KeyboardInterrupt (a traceback, exit 1), not the 130 and one line of the rest."""
    import irpred.cli

    def interrupted() -> None:
        raise KeyboardInterrupt

    monkeypatch.setattr(irpred.cli, "build_parser", interrupted)
    assert main(["drive", "--planner", "idm"]) == 130
    assert capsys.readouterr().err == "interrupted\n"


# ----------------------------------------------------------------------- 4: demo --config's risk section


@pytest.mark.parametrize("static", [True, False])
def test_session_39_demo_config_fields_beside_the_risk_section_are_refused(
        tmp_path: Path, capsys: pytest.CaptureFixture[str], static: bool) -> None:
    """``w_risk: 3`` beside a ``risk:`` section was dropped without a word (the section alone was
    read): the demo scored with the default weight. Exit 2 naming the file and the field."""
    config = tmp_path / "risk.yaml"
    config.write_text("w_risk: 3.0\nrisk:\n  w_jerk: 0.1\n")
    argv = ["demo", "--config", str(config)]
    argv += ["--static", "--out", str(tmp_path / "s.png")] if static else \
        ["--out-dir", str(tmp_path / "out"), "--max-duration", "0.2"]
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert f"{config}: w_risk beside the 'risk' section would be ignored" in err, err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["risk.yaml"]


# ----------------------------------------------------------------------- 5: pictures and tables written whole


def _interrupt_the_image_writer(monkeypatch: pytest.MonkeyPatch) -> None:
    """matplotlib's raster writer writes some bytes of the file, then a Ctrl-C arrives (or the disk fills)."""
    import io

    import matplotlib.image

    real = matplotlib.image.imsave

    def half(fname: object, *args: object, **kwargs: object) -> None:
        if isinstance(fname, io.BytesIO):  # matplotlib's own renders, not the destination
            return real(fname, *args, **kwargs)
        with open(fname, "wb") as fh:  # type: ignore[call-overload]
            fh.write(b"\x89PNG partial")
        raise KeyboardInterrupt

    monkeypatch.setattr(matplotlib.image, "imsave", half)


def test_session_39_an_interrupted_picture_or_table_leaves_the_earlier_one_whole(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str],
        small_highway_cache: Path) -> None:
    """``demo --static --out``, ``drive --out-dir`` (table.md, comparison.png) and ``data show --out``
    wrote their destination in place: a Ctrl-C or a full disk mid-write left a truncated file instead
    of the earlier run's. Now each is written beside it and moved there whole."""
    cmp_dir = tmp_path / "cmp"
    runs = {
        tmp_path / "s.png": ["demo", "--static", "--top", "1", "--out", str(tmp_path / "s.png")],
        cmp_dir / "comparison.png": ["drive", "--compare", "idm,yield", *QUICK, "--out-dir", str(cmp_dir)],
        tmp_path / "scene.png": ["data", "show", str(small_highway_cache), "--index", "0",
                                 "--out", str(tmp_path / "scene.png")],
    }
    for argv in runs.values():
        assert main(argv) == 0, argv
    before = {path: path.read_bytes() for path in [*runs, cmp_dir / "table.md"]}
    _interrupt_the_image_writer(monkeypatch)
    for argv in runs.values():
        assert main(argv) == 130, argv
    for path, content in before.items():
        assert path.read_bytes() == content, path
    assert sorted(p.name for p in cmp_dir.iterdir()) == ["comparison.png", "table.md"]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["cmp", "s.png", "scene.png"]


# ----------------------------------------------------------------------- 6: an option the environment ignores


@pytest.mark.parametrize("env", ["roundabout-v0", "merge-v0"])
def test_session_39_spawn_probability_for_an_env_without_spawning_is_refused(
        tmp_path: Path, capsys: pytest.CaptureFixture[str], env: str) -> None:
    """``data generate highway --env merge-v0 --spawn-probability 0.1``: only intersection-v0 spawns
    traffic, so the value was ignored without a word (and the cache built as if it had been used)."""
    out = tmp_path / "cache"
    assert main(["data", "generate", "highway", "--env", env, "--spawn-probability", "0.1", "--episodes", "1",
                 "--out", str(out), "--quiet", "--workers", "1"]) == 2
    assert f"--spawn-probability has no effect with --env {env}" in capsys.readouterr().err
    assert not out.exists()


# ----------------------------------------------------------------------- 7: --help of every option


def _every_option() -> list[tuple[str, object, object]]:
    import argparse

    from irpred.cli import build_parser

    found: list[tuple[str, object, object]] = []

    def walk(parser: argparse.ArgumentParser, name: str) -> None:
        for action in parser._actions:
            if isinstance(action, argparse._SubParsersAction):
                for sub, child in action.choices.items():
                    walk(child, f"{name} {sub}")
            elif action.option_strings and action.dest not in ("help", "version"):
                found.append((f"{name} {action.option_strings[0]}", action, parser))
    walk(build_parser(), "irpred")
    return found


def test_session_39_every_option_has_help_that_shows_its_default() -> None:
    """``data generate highway --episodes-per-shard``, ``report --epochs`` / ``--seed``, ``evaluate
    --no-progress`` and others had no help at all, and ``--env``, ``--seed``, ``report --jobs`` /
    ``--bootstrap`` / ``--examples`` did not show their defaults. A default other than None or False
    must be shown (the help formatter's own "(default: ...)" counts)."""
    import argparse

    missing = []
    for name, action, parser in _every_option():
        assert isinstance(action, argparse.Action) and isinstance(parser, argparse.ArgumentParser)
        text = parser._get_formatter()._expand_help(action) if action.help else ""
        shown = "default" in text.lower() or issubclass(parser.formatter_class, argparse.ArgumentDefaultsHelpFormatter)
        if not action.help or (action.default is not None and action.default is not False and not shown):
            missing.append(name)
    assert missing == []


def test_session_39_report_budget_flags_state_the_budget_defaults() -> None:
    """The budget flags' help states Budget's defaults ("else N"), which the parser cannot import."""
    import dataclasses

    from irpred.report.rows import Budget

    helps = {name.split()[-1]: action.help for name, action, _ in _every_option() if name.startswith("irpred report")}
    for field in dataclasses.fields(Budget):
        assert f"else {getattr(Budget(), field.name)})" in str(helps["--" + field.name.replace("_", "-")]), field.name


# ----------------------------------------------------------------------- 8: evaluate --json into the cache


def test_session_39_evaluate_json_onto_a_file_of_the_cache_it_reads_is_refused(
        tmp_path: Path, capsys: pytest.CaptureFixture[str], small_highway_cache: Path) -> None:
    """``evaluate --data DIR --json DIR/index.json`` replaced the cache's index with the metrics: the
    cache could no longer be read (``data stats``: "not a scene-cache index"). Exit 2 before the work."""
    import shutil

    cache = tmp_path / "cache"
    shutil.copytree(small_highway_cache, cache)
    before = {p.name: p.read_bytes() for p in cache.iterdir()}
    shard_json = next(p.name for p in cache.iterdir() if p.name.startswith("shard_") and p.suffix == ".json")
    for name in ("index.json", shard_json):
        assert main(["evaluate", "--checkpoint", "reference", "--data", str(cache), "--max-samples", "2",
                     "--no-progress", "--json", str(cache / name)]) == 2
        assert "would overwrite a file of the scene cache" in capsys.readouterr().err
    assert {p.name: p.read_bytes() for p in cache.iterdir()} == before


# ----------------------------------------------------------------------- 9: --trace onto another kind of file


def test_session_39_trace_onto_a_file_that_is_no_trace_is_refused(tmp_path: Path,
                                                                  capsys: pytest.CaptureFixture[str]) -> None:
    """``--trace FILE`` appends, and appended to any file: ``--trace r.json`` of a results file left it
    no longer valid JSON. An existing FILE must now be a trace; a trace (or an empty file) still grows."""
    import json

    results = tmp_path / "r.json"
    assert main(["drive", "--planner", "idm", *QUICK, "--json", str(results)]) == 0
    before = results.read_bytes()
    lattice = ["drive", "--planner", "cv-risk", "--episodes", "1", "--max-duration", "0.2", "--quiet"]
    for victim in (results, tmp_path / "notes.txt"):
        if not victim.exists():
            victim.write_text("my notes\n")
        content = victim.read_bytes()
        capsys.readouterr()
        assert main([*lattice, "--trace", str(victim)]) == 2
        assert f"--trace: {victim} exists and is not a trace" in capsys.readouterr().err
        assert victim.read_bytes() == content
    assert json.loads(results.read_bytes()) == json.loads(before)
    trace = tmp_path / "t.jsonl"
    trace.touch()
    assert main([*lattice, "--seed", "1", "--trace", str(trace)]) == 0
    first = len(trace.read_text().splitlines())
    assert main([*lattice, "--seed", "2", "--trace", str(trace)]) == 0
    lines = trace.read_text().splitlines()
    assert 0 < first < len(lines) and {json.loads(line)["seed"] for line in lines} == {1, 2}


# ----------------------------------------------------------------------- 10: drive --episodes without bound


def test_session_39_drive_refuses_more_episodes_than_data_generate_does(
        capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch) -> None:
    """``drive --episodes 1000000000`` (a zero too many) built the list of a billion seeds before
    anything else: tens of GB, a MemoryError (exit 1) or the machine's memory gone. Refused as
    ``data generate`` refuses it, at the same bound, before any work."""
    from irpred.data.generate import MAX_EPISODES

    def no_episodes(*args: object, **kwargs: object) -> None:
        raise AssertionError("an episode was driven")

    monkeypatch.setattr("irpred.planning.highway.run_episode", no_episodes)

    assert main(["drive", "--planner", "idm", "--episodes", str(MAX_EPISODES + 1), "--quiet"]) == 2
    assert f"--episodes must be <= {MAX_EPISODES:,}, got {MAX_EPISODES + 1}" in capsys.readouterr().err


# ----------------------------------------------------------------------- 11: --out-dir where a file goes


def test_session_39_an_out_dir_where_another_option_writes_a_file_is_refused(
        tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch) -> None:
    """``--json r --out-dir r`` (or ``--trace r``, or ``--out-dir r/sub``) drove every episode, wrote
    the file r, then failed "[Errno 17] File exists" (exit 1) making the folder. Exit 2 before any work."""
    def no_episodes(*args: object, **kwargs: object) -> None:
        raise AssertionError("an episode was driven")

    monkeypatch.setattr("irpred.planning.highway.run_episode", no_episodes)
    r = tmp_path / "r"
    cases = [
        ["--json", str(r), "--out-dir", str(r)],
        ["--trace", str(r), "--out-dir", str(r / "sub")],
        ["--video", str(tmp_path / "v.gif"), "--out-dir", str(tmp_path / "v.gif")],
    ]
    for extra in cases:
        capsys.readouterr()
        assert main(["drive", "--planner", "idm", *QUICK, *extra]) == 2, extra
        assert "the folder would be made where" in capsys.readouterr().err, extra
    assert list(tmp_path.iterdir()) == []


# ----------------------------------------------------------------------- 12: data generate's errors name the option


@pytest.mark.parametrize(("argv", "expected"), [
    (["highway", "--episodes", "1", "--spawn-probability", "nan"], "error: --spawn-probability must lie in [0, 1]"),
    (["highway", "--episodes", "1", "--seed", "-5"], "error: --seed must be an integer >= 0, got -5"),
    (["highway", "--episodes", "1", "--policy-mix", "yield=1,foo=2"], "error: --policy-mix: unknown policies"),
    (["benchmark", "--scale", "0.001", "--seed", "-1"], "argument --seed: must be >= 0, got -1"),
])
def test_session_39_data_generate_errors_name_the_option(tmp_path: Path, capsys: pytest.CaptureFixture[str],
                                                          argv: list[str], expected: str) -> None:
    """``--spawn-probability nan`` / ``--seed -5`` / ``--policy-mix yield=1,foo=2`` were refused as
    "HighwayConfig.spawn_probability must ...", a name the user never wrote. Now the option's."""
    try:
        code = main(["data", "generate", *argv, "--out", str(tmp_path / "c"), "--quiet"])
    except SystemExit as exc:  # argparse's own usage error
        code = exc.code  # type: ignore[assignment]
    assert code == 2
    err = capsys.readouterr().err
    assert expected in err and "HighwayConfig" not in err, err
    assert list(tmp_path.iterdir()) == []



# ----------------------------------------------------------------------- 13: an empty output path


@pytest.mark.parametrize("argv", [
    ["data", "generate", "highway", "--episodes", "1", "--quiet", "--out"],
    ["data", "generate", "benchmark", "--scale", "0.001", "--quiet", "--out"],
    ["drive", "--planner", "idm", *QUICK, "--out-dir"],
    ["drive", "--planner", "idm", *QUICK, "--json"],
    ["drive", "--planner", "idm", *QUICK, "--trace"],
    ["drive", "--planner", "idm", *QUICK, "--video"],
    ["evaluate", "--checkpoint", "reference", "--json"],
    ["train", "--config", "smoke", "--out"],
    ["calibrate", "--checkpoint", "reference", "--out"],
    ["report", "--data", "nowhere", "--out"],
    ["demo", "--static", "--out"],
    ["demo", "--out-dir"],
])
def test_session_39_an_empty_output_path_is_a_usage_error(tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
                                                          capsys: pytest.CaptureFixture[str], argv: list[str]) -> None:
    """``--out ""`` (``--out "$DIR"`` with DIR unset) is the current folder: ``data generate`` built its
    cache there, ``drive --out-dir ""`` wrote table.md and comparison.png there, and ``evaluate --json ""``
    wrote no JSON at all. Refused by argparse (exit 2) naming the option."""
    monkeypatch.chdir(tmp_path)
    with pytest.raises(SystemExit) as exc:
        main([*argv, ""])
    assert exc.value.code == 2
    assert f"argument {argv[-1]}" in capsys.readouterr().err
    assert list(tmp_path.iterdir()) == []

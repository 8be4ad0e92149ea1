"""``irpred demo``: the README's first command, and its exit codes."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import pytest

from irpred.cli import main


def test_demo_prints_the_ranking_and_writes_the_picture(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "demo.png"
    assert main(["demo", "--static", "--out", str(out), "--top", "5"]) == 0
    text = capsys.readouterr().out
    assert "225 candidates, 8 agents" in text
    assert text.count("\n") >= 8 and "chosen: candidate" in text
    assert out.stat().st_size > 10_000 and out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_demo_reads_a_yaml_config(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    cfg = tmp_path / "risk.yaml"
    cfg.write_text("risk:\n  harm_model: gidas\n")
    assert main(["demo", "--static", "--config", str(cfg), "--out", str(tmp_path / "d.png")]) == 0


@pytest.mark.parametrize("content", [None, "w_sefety: 1\n", "harm_model: nonsense\n", "- a list\n"])
def test_demo_bad_config_exits_2(tmp_path: Path, content: str | None, capsys: pytest.CaptureFixture[str]) -> None:
    cfg = tmp_path / "risk.yaml"
    if content is not None:
        cfg.write_text(content)
    assert main(["demo", "--static", "--config", str(cfg), "--out", str(tmp_path / "d.png")]) == 2
    assert "irpred demo: error:" in capsys.readouterr().err


class _Built(Exception):
    """Raised once the planner is built: the episode is not driven."""


@pytest.mark.parametrize("suffix", [".yaml", ".json"])
def test_demo_closed_loop_config_overrides_every_field_it_sets(tmp_path: Path, suffix: str,
                                                              monkeypatch: pytest.MonkeyPatch) -> None:
    """Regression (session 33): the closed loop passed on only the fields of ``--config`` whose values
    differ from the core's RiskConfig defaults, so ``w_risk: 1.0`` and ``w_jerk: 0.0`` (the core's
    values) left the planner at planning_risk_config's 6 and 0.002 without a word."""
    import irpred.planning.allocator
    import irpred.planning.registry

    got: dict[str, float] = {}
    build = irpred.planning.registry.build_planner

    def spy(*args: Any, **kwargs: Any) -> Any:
        risk = build(*args, **kwargs).risk_config
        got.update(w_risk=risk.w_risk, w_jerk=risk.w_jerk, w_speed=risk.w_speed)
        raise _Built

    monkeypatch.setattr(irpred.planning.registry, "build_planner", spy)
    monkeypatch.setattr(irpred.planning.allocator, "keep_freed_memory", lambda: None)
    cfg = tmp_path / f"risk{suffix}"
    cfg.write_text('{"w_risk": 1.0, "w_jerk": 0.0, "w_speed": 0.3}\n')  # JSON is YAML too
    main(["demo", "--config", str(cfg), "--no-video", "--out-dir", str(tmp_path / "out")])  # stops at _Built
    assert got == {"w_risk": 1.0, "w_jerk": 0.0, "w_speed": 0.3}


def test_demo_closed_loop_config_refused_with_the_planner_fields(tmp_path: Path,
                                                                capsys: pytest.CaptureFixture[str]) -> None:
    cfg = tmp_path / "risk.yaml"
    cfg.write_text("desired_speed: null\n")  # the planner's speed term needs a desired speed
    assert main(["demo", "--config", str(cfg), "--no-video", "--out-dir", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err
    assert f"irpred demo: error: {cfg}:" in err and "building the planner" not in err


@pytest.mark.parametrize(("argv", "named"), [
    (["--static", "--seed", "3"], "--seed has no effect with --static"),
    (["--static", "--compile-predictor", "--no-video"], "--no-video, --compile-predictor have no effect with --static"),
    (["--top", "3", "--max-duration", "0.1"], "--top has no effect with the closed loop"),
])
def test_demo_refuses_the_other_modes_options(tmp_path: Path, argv: list[str], named: str,
                                              capsys: pytest.CaptureFixture[str],
                                              monkeypatch: pytest.MonkeyPatch) -> None:
    # Refused before any work: nothing is written (the default outputs, out/..., would land in
    # tmp_path), no episode is driven.
    monkeypatch.chdir(tmp_path)
    assert main(["demo", *argv]) == 2
    assert f"irpred demo: error: {named}" in capsys.readouterr().err
    assert not list(tmp_path.iterdir())


@pytest.mark.parametrize(("argv", "named"), [
    (["--every", "0"], "argument --every: must be >= 1, got 0"),
    (["--threads", "0"], "argument --threads: must be >= 1, got 0"),
    (["--static", "--top", "-1"], "argument --top: must be >= 1, got -1"),
    (["--static", "--top", "x"], "argument --top: invalid int value: 'x'"),
    (["--max-duration", "0"], "argument --max-duration: must be > 0 and finite, got 0"),
    (["--max-duration", "inf"], "argument --max-duration: must be > 0 and finite, got inf"),
])
def test_demo_refuses_a_bad_count_before_any_work(tmp_path: Path, argv: list[str], named: str,
                                                  capsys: pytest.CaptureFixture[str],
                                                  monkeypatch: pytest.MonkeyPatch) -> None:
    # Regression (session 31): `--every 0` drove the episode's first cycle, then failed with
    # "integer modulo by zero" (exit code 1); `--top -1` printed all but the last candidate.
    monkeypatch.chdir(tmp_path)
    with pytest.raises(SystemExit) as info:
        main(["demo", *argv])
    assert info.value.code == 2
    assert named in capsys.readouterr().err
    assert not list(tmp_path.iterdir())


def test_drive_refuses_zero_threads_before_any_episode(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as info:
        main(["drive", "--threads", "0", "--episodes", "1"])
    assert info.value.code == 2
    err = capsys.readouterr().err
    assert "argument --threads: must be >= 1, got 0" in err and "episode/s" not in err


def test_demo_accepts_an_option_of_the_other_mode_at_its_default(tmp_path: Path) -> None:
    # A value equal to the default changes nothing either way, so it is not refused (a wrapper script
    # may pass it to both modes).
    assert main(["demo", "--static", "--seed", "7", "--out", str(tmp_path / "d.png"), "--top", "1"]) == 0


def test_help_and_version_exit_0(capsys: pytest.CaptureFixture[str]) -> None:
    for argv in (["--help"], ["--version"], ["demo", "--help"]):
        with pytest.raises(SystemExit) as info:
            main(argv)
        assert info.value.code == 0


def test_static_demo_refuses_an_out_that_is_no_image_file(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    # Regression (session 32): "--out dir/figure" wrote figure.png and printed "wrote dir/figure", an
    # existing folder got "folder.png" beside it, and ".xyz" failed only after the scoring
    (tmp_path / "folder.png").mkdir()
    for out in ("figure", "folder.png", "pic.xyz"):
        assert main(["demo", "--static", "--out", str(tmp_path / out)]) == 2
        err = capsys.readouterr()
        assert "--out:" in err.err and "must be an image file name" in err.err and "scored" not in err.out
    assert sorted(p.name for p in tmp_path.iterdir()) == ["folder.png"]

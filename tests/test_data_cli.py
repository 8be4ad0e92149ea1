"""``irpred data ...`` end to end: help, stats, show, exit codes on bad input."""

from __future__ import annotations

from pathlib import Path

import pytest

from irpred.cli import main


def test_help(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as exit_info:
        main(["data", "--help"])
    assert exit_info.value.code == 0
    out = capsys.readouterr().out
    assert all(word in out for word in ("generate", "convert", "stats", "show"))


def test_stats_prints_balance_per_split(small_highway_cache: Path, capsys: pytest.CaptureFixture[str]
                                        ) -> None:
    assert main(["data", "stats", str(small_highway_cache)]) == 0
    out = capsys.readouterr().out
    for text in ("[all] samples", "[train]", "[val]", "[test]", "accident", "lateral (all agents): left",
                 "agent types: car", "agrees with the heading rule"):
        assert text in out
    assert main(["data", "stats", str(small_highway_cache), "--json"]) == 0
    assert '"splits"' in capsys.readouterr().out


def test_show_writes_a_picture(small_highway_cache: Path, tmp_path: Path) -> None:
    out = tmp_path / "scene.png"
    assert main(["data", "show", str(small_highway_cache), "--index", "3", "--out", str(out)]) == 0
    assert out.stat().st_size > 10_000 and out.read_bytes()[:4] == b"\x89PNG"


def test_bad_input_exits_2(small_highway_cache: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
                           ) -> None:
    assert main(["data", "show", str(small_highway_cache), "--index", "100000", "--out", str(tmp_path / "x.png")]) == 2
    assert "out of range" in capsys.readouterr().err
    assert main(["data", "stats", str(tmp_path)]) == 2
    assert "not a scene cache" in capsys.readouterr().err
    assert main(["data", "generate", "highway", "--episodes", "1", "--out", str(tmp_path / "g"),
                 "--policy-mix", "yield"]) == 2
    assert "NAME=WEIGHT" in capsys.readouterr().err
    bad_cfg = tmp_path / "cfg.yaml"
    bad_cfg.write_text("max_agents: -1\n")
    assert main(["data", "generate", "highway", "--episodes", "1", "--out", str(tmp_path / "h"),
                 "--config", str(bad_cfg)]) == 2
    assert "cfg.yaml" in capsys.readouterr().err
    with pytest.raises(SystemExit) as exit_info:
        main(["data", "generate", "highway", "--out", str(tmp_path / "i")])  # --episodes missing
    assert exit_info.value.code == 2


def test_unbounded_counts_and_folder_outputs_are_usage_errors(small_highway_cache: Path, tmp_path: Path,
                                                              capsys: pytest.CaptureFixture[str]) -> None:
    """Regression (session 33): ``generate benchmark --scale inf`` failed as "cannot convert float infinity
    to integer" (exit 1); ``generate highway --episodes 100000000`` listed its plan for a minute until a bare
    MemoryError; ``data show --out DIR.png`` onto a folder drew the scene, then failed "[Errno 21] Is a
    directory" (exit 1). Each is now a usage error naming the option, before any work."""
    for scale in ("inf", "1e9"):
        assert main(["data", "generate", "benchmark", "--out", str(tmp_path / "b"), "--scale", scale]) == 2
        assert "--scale must be > 0 and <= " in capsys.readouterr().err
    assert not (tmp_path / "b").exists()
    assert main(["data", "generate", "highway", "--episodes", "100000000", "--out", str(tmp_path / "g")]) == 2
    assert "--episodes (100000000) must be <= 1,000,000" in capsys.readouterr().err
    folder = tmp_path / "pic.png"
    folder.mkdir()
    assert main(["data", "show", str(small_highway_cache), "--index", "0", "--out", str(folder)]) == 2
    assert f"out: {folder} is a folder, not a file" in capsys.readouterr().err


def test_stats_counts_equal_a_count_from_the_shards_and_show_the_heading_rule(
        small_highway_cache: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """Regression (session 33): ``data stats`` printed only the source's lateral labels (highway-env routes,
    29 / 41 / 30 %), never the heading rule's classes (the spec's labels, what ``intention_rule`` trains on,
    about 3 / 93 / 4 %) that the README's table quotes from it. Every count is checked against the shards."""
    import json

    import numpy as np

    from irpred.scene import LATERAL

    assert main(["data", "stats", str(small_highway_cache), "--json"]) == 0
    stats = json.loads(capsys.readouterr().out)["splits"]
    want: dict[str, dict[str, int]] = {}
    for path in sorted(small_highway_cache.glob("shard_*.npz")):
        with np.load(path) as z:
            off = z["agent_offsets"]
            for i, text in enumerate(z["meta_json"]):
                meta = json.loads(str(text))
                real = z["agent_mask"][off[i]:off[i + 1]]
                for split in (meta["split"], "all"):
                    w = want.setdefault(split, {})
                    w["samples"] = w.get("samples", 0) + 1
                    w["accident"] = w.get("accident", 0) + int(meta["accident"])
                    for key, field in (("lateral", "intention"), ("lateral_rule", "intention_rule")):
                        for code in z[field][off[i]:off[i + 1]][real][:, 0]:
                            if code >= 0:
                                w[f"{key}:{LATERAL[code]}"] = w.get(f"{key}:{LATERAL[code]}", 0) + 1
    for split, w in want.items():
        got = stats[split]
        assert (got["samples"], got["accident"]) == (w["samples"], w["accident"])
        for key in ("lateral", "lateral_rule"):
            assert {f"{key}:{c}": n for c, n in got[key].items() if n} == \
                {k: n for k, n in w.items() if k.startswith(key + ":")}
    assert main(["data", "stats", str(small_highway_cache)]) == 0
    assert "lateral (all agents, heading rule): left" in capsys.readouterr().out

"""The README's quick-start runs as written; its commands parse; its closed-loop figures recompute from
the episode files in docs/ that it names (session 38)."""

from __future__ import annotations

import contextlib
import io
import json
import math
import re
import shlex
from pathlib import Path
from typing import Any

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]
README = ROOT / "README.md"
BENCHES_README = ROOT / "benches" / "README.md"
DOCS = ROOT / "docs"


def test_quick_start_snippet_runs() -> None:
    blocks = re.findall(r"```python\n(.*?)```", README.read_text(), re.S)
    assert blocks, "README has no python block"
    namespace: dict[str, object] = {}
    exec(compile(blocks[0], str(README), "exec"), namespace)  # noqa: S102 - our own README
    scores = namespace["scores"]
    assert scores.cost.shape == (225,)  # type: ignore[attr-defined]
    assert 0 <= scores.best < 225  # type: ignore[attr-defined]


# --- the commands ------------------------------------------------------------------------------------


def _shell_commands(path: Path) -> list[tuple[int, str]]:
    """(line, command) of every command line in the file's ```bash blocks (continuations joined, comments
    dropped)."""
    out: list[tuple[int, str]] = []
    in_block, buf, start = False, "", 0
    for i, line in enumerate(path.read_text().splitlines(), 1):
        if line.startswith("```"):
            in_block = line.strip() == "```bash" if not in_block else False
            continue
        if not in_block or line.lstrip().startswith("#"):
            continue
        text = re.sub(r"\s+#.*$", "", line).strip()
        buf, start = (buf + " " + text, start) if buf else (text, i)
        if buf.endswith("\\"):
            buf = buf[:-1]
            continue
        if buf:
            out.append((start, buf))
        buf = ""
    return out


def _irpred_argv(command: str) -> list[str] | None:
    """The arguments after ``irpred`` (or ``torchrun ... -m irpred``), optional ``[...]`` parts included;
    None when the line runs something else."""
    command = re.sub(r"\[([^\]]*)\]", lambda m: m.group(1).split("|")[0], command)  # [--skip-bad], [--x a|b]
    tokens = shlex.split(command)
    while tokens and re.match(r"^[A-Z_]+=", tokens[0]):  # VAR=value prefixes
        tokens = tokens[1:]
    if tokens[:1] == ["irpred"]:
        return tokens[1:]
    if tokens[:1] == ["torchrun"] and "irpred" in tokens:
        return tokens[tokens.index("irpred") + 1:]
    return None


def test_every_irpred_command_of_the_readmes_parses_session_38() -> None:
    """Session 38: every ``irpred`` command shown in a bash block of README.md and benches/README.md is
    one the CLI's parser accepts (the command itself is not run)."""
    from irpred.cli import build_parser

    checked, failures = 0, []
    for path in (README, BENCHES_README):
        for line, command in _shell_commands(path):
            argv = _irpred_argv(command)
            if argv is None:
                continue
            checked += 1
            err = io.StringIO()
            try:
                with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
                    build_parser().parse_args(argv)
            except SystemExit:
                failures.append(f"{path.name}:{line}: {command}: {err.getvalue().strip().splitlines()[-1:]}")
    assert checked >= 25, checked  # the README's drive, data, train, evaluate, calibrate, report and demo lines
    assert not failures, "\n".join(failures)


def test_bench_planning_comment_matches_the_make_target_session_38() -> None:
    """Session 38: the README called ``python benches/bench_planning.py --episodes 3 --threads 2`` what
    ``make bench-planning`` runs; the target runs the script with its defaults (4 episodes)."""
    makefile = (ROOT / "Makefile").read_text()
    target = re.search(r"^bench-planning:.*\n\t(.*)$", makefile, re.M)
    assert target is not None and target.group(1).strip().endswith("benches/bench_planning.py")
    assert "--episodes 3 --threads 2      # make bench-planning" not in README.read_text()


# --- the closed-loop figures -------------------------------------------------------------------------
# An implementation of its own of the summary's rules (irpred.planning.evaluate's module docstring), so
# that the check covers the code's summary and the README alike.


def _wilson(k: int, n: int, z: float = 1.96) -> tuple[float, float]:
    p = k / n
    den = 1 + z * z / n
    centre, half = (p + z * z / (2 * n)) / den, z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / den
    return max(0.0, centre - half), min(1.0, centre + half)


def _mcnemar(a: int, b: int) -> float:
    n, k = a + b, min(a, b)
    return 1.0 if n == 0 else min(1.0, 2 * sum(math.comb(n, i) for i in range(k + 1)) / 2**n)


def _bootstrap(values: np.ndarray) -> tuple[float, float]:
    """The documented interval: 2,000 resamples of index positions (seed 0), 2.5 / 97.5 percentiles."""
    rng = np.random.default_rng(0)
    means = values[rng.integers(0, len(values), size=(2000, len(values)))].mean(axis=1)
    return float(np.percentile(means, 2.5)), float(np.percentile(means, 97.5))


def _episodes(name: str, planner: str | None = None) -> list[dict[str, Any]]:
    eps = json.loads((DOCS / name).read_text())["episodes"]
    return sorted((e for e in eps if planner is None or e["planner"] == planner), key=lambda e: e["seed"])


def _figures(eps: list[dict[str, Any]]) -> dict[str, Any]:
    n = len(eps)
    crashes = sum(e["crashed"] for e in eps)
    harm = np.array([e["crash_harm"] for e in eps], dtype=float)
    timeouts = [e for e in eps if not e["crashed"] and not e["arrived"]]
    return {"n": n, "crashes": crashes, "rate": crashes / n, "wilson": _wilson(crashes, n),
            "harm": float(harm.mean()), "harm_ci": _bootstrap(harm),
            "arrived": sum(e["arrived"] for e in eps), "arrival_rate": sum(e["arrived"] for e in eps) / n,
            "timeouts": len(timeouts), "timeouts_traffic": sum(e["traffic_crashes"] > 0 for e in timeouts),
            "speed": float(np.mean([e["mean_speed"] for e in eps])),
            "time": float(np.mean([e["duration_s"] for e in eps])),
            "jerk": float(np.median([e["max_abs_jerk"] for e in eps])),
            "ttc": float(np.median([math.inf if e["min_ttc"] is None else e["min_ttc"] for e in eps]))}


def _paired(reference: list[dict[str, Any]], other: list[dict[str, Any]]) -> dict[str, Any]:
    ref, oth = {e["seed"]: e for e in reference}, {e["seed"]: e for e in other}
    seeds = sorted(set(ref) & set(oth))
    only_ref = sum(ref[s]["crashed"] and not oth[s]["crashed"] for s in seeds)
    only_oth = sum(oth[s]["crashed"] and not ref[s]["crashed"] for s in seeds)
    diff = np.array([oth[s]["crash_harm"] - ref[s]["crash_harm"] for s in seeds])
    return {"crashes": (sum(oth[s]["crashed"] for s in seeds), sum(ref[s]["crashed"] for s in seeds)),
            "only": (only_oth, only_ref), "p": _mcnemar(only_oth, only_ref), "diff": float(diff.mean()),
            "ci": _bootstrap(diff)}


def _table_rows(marker: str, count: int) -> list[tuple[int, list[str]]]:
    """The first ``count`` body rows of the Markdown table after the README line holding ``marker``,
    cells stripped of bold and code marks."""
    lines = README.read_text().splitlines()
    start = next(i for i, line in enumerate(lines) if marker in line)
    rows: list[tuple[int, list[str]]] = []
    for i in range(start + 1, len(lines)):
        line = lines[i]
        if not line.startswith("|"):
            if rows:
                break
            continue
        cells = [c.strip().replace("*", "").replace("`", "") for c in line.strip().strip("|").split("|")]
        if line.startswith("|---") or cells[0].startswith("planner"):
            continue
        rows.append((i + 1, cells))
        if len(rows) == count:
            break
    assert len(rows) == count, (marker, rows)
    return rows


def _shown(text: str, value: float) -> bool:
    """``text`` is ``value`` rounded to as many decimals as ``text`` shows."""
    decimals = len(text.split(".")[1]) if "." in text else 0
    return f"{value:.{decimals}f}" == text


_INTERVAL = re.compile(r"([\d.]+) \(([\d.]+)-([\d.]+)\)")


def _check_row(where: str, cells: list[str], f: dict[str, Any]) -> list[str]:
    """A row of planner | [env |] episodes | crash rate (CI) | harm (CI) | arrived [(n)] | speed | time |
    jerk | TTC [| cycle]."""
    bad = []
    rate, harm = (_INTERVAL.fullmatch(c) for c in cells[:2])
    arrived = re.fullmatch(r"([\d.]+)(?: \((\d+)\))?", cells[2])
    assert rate and harm and arrived, (where, cells)
    pairs = [(rate[1], f["rate"]), (rate[2], f["wilson"][0]), (rate[3], f["wilson"][1]), (harm[1], f["harm"]),
             (harm[2], f["harm_ci"][0]), (harm[3], f["harm_ci"][1]), (arrived[1], f["arrival_rate"]),
             (cells[3], f["speed"]), (cells[4], f["time"]), (cells[5], f["jerk"]), (cells[6], f["ttc"])]
    if arrived[2]:
        pairs.append((arrived[2], f["arrived"]))
    for name, (text, value) in zip(("crash rate", "Wilson low", "Wilson high", "harm", "harm low", "harm high",
                                    "arrived", "speed", "time", "jerk", "TTC", "arrivals"), pairs):
        if not _shown(text, value):
            bad.append(f"{where}: {name} {text}, the file gives {value:.6g}")
    return bad


@pytest.mark.parametrize("marker, name", [
    ("### Closed-loop results (intersection-v0, seeds 1000-1299", "closed_loop_intersection.json"),
    ("**Replication on fresh seeds 1300-1599**", "closed_loop_intersection_replication_s33.json"),
])
def test_intersection_tables_recompute_from_their_files_session_38(marker: str, name: str) -> None:
    """Session 38: every cell of the README's intersection-v0 tables is what its episode file gives."""
    eps = _episodes(name)
    bad = []
    for line, cells in _table_rows(marker, 5):
        planner = cells[0].split(" ")[0]
        mine = [e for e in eps if e["planner"] == planner]
        assert cells[1] == str(len(mine))
        bad += _check_row(f"README:{line} {planner}", cells[2:], _figures(mine))
    assert not bad, "\n".join(bad)


def test_roundabout_merge_table_recomputes_from_its_files_session_38() -> None:
    """Session 38: every cell of the roundabout-v0 / merge-v0 table is what its episode files give (the
    cycle latencies from the files' summaries: the episodes were stored without them)."""
    bad = []
    for line, cells in _table_rows("### roundabout-v0 and merge-v0 (seeds 1000-1099", 10):
        planner, env = cells[0], cells[1]
        data = json.loads((DOCS / f"closed_loop_{env}.json").read_text())
        mine = sorted((e for e in data["episodes"] if e["planner"] == planner), key=lambda e: e["seed"])
        assert cells[2] == str(len(mine))
        bad += _check_row(f"README:{line} {planner} {env}", cells[3:10], _figures(mine))
        summary = data["summary"][f"{planner}/{env}"]
        if cells[10] != "—":
            median, p99 = cells[10].split(" / ")
            assert _shown(median, summary["cycle_ms_median"]) and _shown(p99, summary["cycle_ms_p99"]), line
    assert not bad, "\n".join(bad)


@pytest.mark.parametrize("marker, name", [
    ("Paired on the same seeds (printed under the table", "closed_loop_intersection.json"),
    ("Paired against `irpred-risk` on roundabout-v0", "closed_loop_roundabout-v0.json"),
])
def test_paired_tables_recompute_from_their_files_session_38(marker: str, name: str) -> None:
    """Session 38: the paired tables' crashes, discordant seeds, McNemar p and harm differences."""
    reference = _episodes(name, "irpred-risk")
    for line, cells in _table_rows(marker, 4):
        r = _paired(reference, _episodes(name, cells[0]))
        assert tuple(int(x) for x in cells[1].split("/")) == r["crashes"], line
        assert tuple(int(x) for x in cells[2].split("/")) == r["only"], line
        digits = len(re.sub(r"^[0.]*", "", cells[3].split("e")[0].replace(".", "")))  # significant ones
        assert float(f"{r['p']:.{digits}g}") == float(cells[3]), (line, r["p"])
        shown = re.fullmatch(r"([+-][\d.]+) \(([+-][\d.]+) to ([+-][\d.]+)\)", cells[4])
        assert shown is not None, line
        assert list(shown.groups()) == [f"{v:+.4f}" for v in (r["diff"], *r["ci"])], line


def _prose(f: dict[str, Any]) -> str:
    return f"{f['crashes']} crashes, {f['arrived']} arrivals, {f['timeouts']} time-outs, {f['speed']:.2f} m/s"


def test_prose_figures_recompute_from_their_files_session_38() -> None:
    """Session 38: figures the README's text quotes from an episode file (the side-pass run read 7.26 m/s;
    its file gives 7.2545, and the four draws before session 33 were said to crash 27 times each, where
    session 13's file holds 25)."""
    text = " ".join(README.read_text().split())
    side_pass = _figures(_episodes("closed_loop_tuning_side-pass_s36.json"))
    assert f"`docs/closed_loop_tuning_side-pass_s36.json`): {_prose(side_pass)}," in text
    baseline = _figures(_episodes("closed_loop_tuning_irpred-risk_s34.json"))
    assert baseline["crashes"] == side_pass["crashes"] and baseline["arrived"] == side_pass["arrived"]
    amd = _figures(_episodes("closed_loop_intersection_irpred-risk_amd.json"))
    s14 = _figures(_episodes("closed_loop_intersection_irpred-risk_s14.json"))
    for f, ttc in ((amd, "0.85"), (s14, "0.84")):
        assert f"{f['crashes']} crashes ({100 * f['rate']:.1f} %, 95 % Wilson " \
               f"{100 * f['wilson'][0]:.1f}-{100 * f['wilson'][1]:.1f} %" in text
        assert f"{f['arrived']} arrivals ({f['arrival_rate']:.2f}), {f['timeouts']} time-outs" in text
        assert f"{f['speed']:.2f} m/s, {f['time']:.1f} s, jerk {f['jerk']:.1f}" in text
        assert _shown(ttc, f["ttc"]) and ttc in text
    assert f"(the four before: {amd['crashes']}-{s14['crashes']} crashes and 0.83 arrivals in each" in text
    keep_clear = _figures(_episodes("closed_loop_tuning_keep-clear_s35.json"))
    assert f"{keep_clear['crashes']} crashes (8 / 6 seeds only one of the two crashed on" in text
    assert f"{keep_clear['arrived']} arrivals (5 / 8 seeds only one arrived on), {keep_clear['timeouts']} " \
           f"time-outs ({keep_clear['timeouts_traffic']} after traffic crashes), {keep_clear['speed']:.2f} " \
           f"against {baseline['speed']:.2f} m/s" in text


def test_readme_api_imports_exist_session_38() -> None:
    """Session 38: the ``from X import a, b`` lines of the README's code blocks import."""
    import importlib

    lines = re.findall(r"^from ([\w.]+) import ([\w, ]+?)\s*(?:#.*)?$",
                       "\n".join(re.findall(r"```(?:text|python)\n(.*?)```", README.read_text(), re.S)), re.M)
    assert len(lines) >= 4, lines
    for module, names in lines:
        mod = importlib.import_module(module)
        for name in (n.strip() for n in names.split(",")):
            assert hasattr(mod, name), f"from {module} import {name}"


def test_drive_json_schema_in_the_readme_is_the_code_s_session_38() -> None:
    """Session 38: the README's JSON schema of ``irpred drive`` names the top-level keys and the episode
    record's fields, in order, as the code writes them."""
    from irpred.planning.highway import EpisodeResult

    text = " ".join(README.read_text().split())
    shown = re.search(r'`\{"config", "summary", "paired", "episodes": \[\{(.*?)\}\]\}`', text)
    assert shown is not None
    fields = [f.strip().strip('"') for f in shown.group(1).split(",")]
    record = EpisodeResult(seed=0, planner="idm", env="intersection-v0", crashed=False, partner=None,
                           crash_harm=0.0, arrived=True, duration_s=1.0, mean_speed=1.0, max_abs_jerk=0.0,
                           min_ttc=None)
    assert fields == list(record.to_json())
    written = json.loads((DOCS / "closed_loop_intersection.json").read_text())
    assert list(written) == ["config", "summary", "paired", "episodes"]


def test_data_table_lateral_shares_say_which_samples_session_38() -> None:
    """Session 38: the Data section's table was said to be ``irpred data stats``'s; its lateral heading-rule
    shares (2.8 / 93.1 / 4.1 % on intersection-v0) are over every 10th sample, and ``data stats`` prints
    2.9 / 92.8 / 4.3 %: the README now quotes those beside the table. Needs the benchmark cache
    (``irpred data generate benchmark --out data_cache/highway``)."""
    cache = ROOT / "data_cache" / "highway"
    if not (cache / "intersection-v0" / "index.json").is_file():
        pytest.skip("no data_cache/highway (irpred data generate benchmark --out data_cache/highway)")
    from irpred.data.stats import compute_stats

    text = " ".join(README.read_text().split())
    shares = []
    for env in ("intersection-v0", "roundabout-v0"):
        counts = compute_stats(cache / env)["splits"]["all"]["lateral_rule"]
        total = sum(counts.values())
        shares.append(" / ".join(f"{100 * counts.get(c, 0) / total:.1f}" for c in ("left", "straight", "right")))
    assert (f"as `data stats` prints them, the lateral shares are {shares[0]} % on intersection-v0, "
            f"{shares[1]} % on roundabout-v0") in text

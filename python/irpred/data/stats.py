"""Class balance of a cache per split: normal/accident, intentions, agent types (``irpred data stats``)."""

from __future__ import annotations

from collections import Counter
from pathlib import Path
from typing import Any

import numpy as np

from irpred.data.cache import load_records, read_index, shard_path
from irpred.data.shards import load_shard
from irpred.scene import AGENT_TYPES, LATERAL, LONGITUDINAL, SPLITS, UNLABELLED, SceneMeta

_KEYS = ("agent_type", "agent_mask", "intention", "intention_rule", "intention_source", "agent_offsets", "meta_json")


def _empty() -> dict[str, Any]:
    return {"samples": 0, "scenarios": set(), "accident": 0, "accident_folder": Counter(), "av_lateral": Counter(),
            "lateral": Counter(), "lateral_rule": Counter(), "longitudinal": Counter(), "agent_type": Counter(),
            "source_labels": 0, "source_agree": 0, "episodes": 0, "episodes_any_crash": 0, "episodes_av_crash": 0}


def compute_stats(root: str | Path, verify: bool = False) -> dict[str, Any]:
    """Counts per split and over all splits ("all"); ``verify`` first checks every shard's SHA-256
    digest (a mismatch raises :class:`~irpred.data.cache.CacheError` naming the shard)."""
    root = Path(root)
    index = read_index(root)
    per: dict[str, dict[str, Any]] = {s: _empty() for s in (*SPLITS, "all")}
    for shard, record in enumerate(load_records(root, verify=verify)):
        for unit in record.get("episodes", []) + record.get("scenarios", []):
            for key in (unit["split"], "all"):
                per[key]["episodes"] += 1
                per[key]["episodes_any_crash"] += bool(unit.get("any_crash", unit.get("collision", False)))
                per[key]["episodes_av_crash"] += bool(unit.get("av_crashed", False))
        arrays = load_shard(shard_path(root, shard), _KEYS)
        off = arrays["agent_offsets"]
        for i, text in enumerate(arrays["meta_json"]):
            meta = SceneMeta.from_json(str(text))
            sl = slice(off[i], off[i + 1])
            real = arrays["agent_mask"][sl]
            intention, rule = arrays["intention"][sl][real], arrays["intention_rule"][sl][real]
            source = arrays["intention_source"][sl][real]
            for key in (meta.split, "all"):
                s = per[key]
                s["samples"] += 1
                s["scenarios"].add(meta.scenario_id)
                s["accident"] += meta.accident
                if meta.accident_folder is not None:
                    s["accident_folder"]["accident" if meta.accident_folder else "normal"] += 1
                if intention[0, 0] != UNLABELLED:
                    s["av_lateral"][LATERAL[intention[0, 0]]] += 1
                s["lateral"].update(LATERAL[c] for c in intention[:, 0] if c != UNLABELLED)
                # the 5 s heading rule's classes (the spec's labels, what intention_rule trains on);
                # "lateral" holds the source's own labels where it states them (routes, DeepAccident meta)
                s["lateral_rule"].update(LATERAL[c] for c in rule[:, 0] if c != UNLABELLED)
                s["longitudinal"].update(LONGITUDINAL[c] for c in intention[:, 1] if c != UNLABELLED)
                s["agent_type"].update(AGENT_TYPES[c] for c in arrays["agent_type"][sl][real])
                both = source & (rule[:, 0] != UNLABELLED)
                s["source_labels"] += int(both.sum())
                s["source_agree"] += int((intention[both, 0] == rule[both, 0]).sum())
    out: dict[str, Any] = {"root": str(root), "source": index["plan"]["source"],
                           "build_seconds_total": index.get("build_seconds_total"),
                           "last_run_wall_seconds": index.get("last_run_wall_seconds"),
                           "skipped": index.get("skipped", []), "splits": {}}
    for key, s in per.items():
        out["splits"][key] = {**{k: (dict(v) if isinstance(v, Counter) else v) for k, v in s.items()},
                              "scenarios": len(s["scenarios"]), "normal": s["samples"] - s["accident"]}
    return out


def _share(count: int, total: int) -> str:
    return f"{count} ({100.0 * count / total:.1f} %)" if total else f"{count}"


def format_stats(stats: dict[str, Any]) -> str:
    """A readable report, one block per split."""
    lines = [f"cache {stats['root']}  source {stats['source']}"]
    if stats.get("build_seconds_total") is not None:
        lines.append(f"build time: {stats['build_seconds_total']:.0f} s of worker time, last run "
                     f"{stats['last_run_wall_seconds']:.0f} s wall")
    for key in ("all", *SPLITS):
        s = stats["splits"][key]
        n = s["samples"]
        lines.append(f"\n[{key}] samples {n}  scenarios {s['scenarios']}")
        if n == 0:
            continue
        lines.append(f"  normal {_share(s['normal'], n)}  accident {_share(s['accident'], n)}"
                     "  (accident = window ends within the accident window before a crash)")
        if s["accident_folder"]:
            af = s["accident_folder"]
            lines.append(f"  folder family: normal {_share(af.get('normal', 0), n)}  accident "
                         f"{_share(af.get('accident', 0), n)}  (paper-style grouping)")
        if s["episodes"]:
            lines.append(f"  episodes/scenarios {s['episodes']}: with any crash "
                         f"{_share(s['episodes_any_crash'], s['episodes'])}, AV crash "
                         f"{_share(s['episodes_av_crash'], s['episodes'])}")
        for name, classes in (("lateral (all agents)", LATERAL), ("lateral (AV)", LATERAL),
                              ("lateral (all agents, heading rule)", LATERAL),
                              ("longitudinal (all agents)", LONGITUDINAL), ("agent types", AGENT_TYPES)):
            counts = s[{"lateral (all agents)": "lateral", "lateral (AV)": "av_lateral",
                        "lateral (all agents, heading rule)": "lateral_rule",
                        "longitudinal (all agents)": "longitudinal", "agent types": "agent_type"}[name]]
            total = sum(counts.values())
            shown = [f"{c} {_share(counts.get(c, 0), total)}" for c in classes
                     if counts.get(c, 0) or name != "agent types"]
            lines.append(f"  {name}: " + ", ".join(shown))
        if s["source_labels"]:
            lines.append(f"  source lateral label agrees with the heading rule: "
                         f"{_share(s['source_agree'], s['source_labels'])} of source-labelled agents")
    if stats["skipped"]:
        lines.append(f"\nskipped {len(stats['skipped'])} scenario(s):")
        lines.extend(f"  {item['scenario']}: {item['error']}" for item in stats["skipped"])
    return "\n".join(lines)


def balance_targets_met(stats: dict[str, Any], accident_share: float = 0.15, lateral_share: float = 0.15) -> bool:
    """The built-in benchmark's targets (issue 3): accident samples and each lateral class >= 15 %."""
    s = stats["splits"]["all"]
    total_lateral = sum(s["lateral"].values())
    return bool(s["samples"]) and s["accident"] >= accident_share * s["samples"] and total_lateral > 0 and all(
        s["lateral"].get(c, 0) >= lateral_share * total_lateral for c in LATERAL)


def as_array(counts: dict[str, int], classes: tuple[str, ...]) -> np.ndarray:
    return np.array([counts.get(c, 0) for c in classes])

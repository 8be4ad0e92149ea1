"""``irpred drive``: closed-loop episodes in highway-env with a named planner, comparisons, merging."""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import sys
from pathlib import Path
from typing import Any

from irpred._argtypes import file_identity, non_negative_int, output_path, positive_float, thread_count
from irpred.planning.evaluate import OUTCOMES
from irpred.planning.highway import DRIVE_ENVS as ENV_NAMES
from irpred.planning.highway import DriveConfig
from irpred.planning.lattice import DRIVE_LATTICE, LATTICE_PRESETS, LatticeConfig, PlanningError
from irpred.planning.registry import (
    DRIVE_CONSISTENCY,
    DRIVE_CV_HEDGE,
    DRIVE_IGNORE_FOLLOWERS,
    DRIVE_KEEP_CLEAR,
    DRIVE_RESTART_HEDGE,
    DRIVE_START_ACCELERATIONS,
    PLANNERS,
)

PLANNER_NAMES = tuple(PLANNERS)
# --planner's default: the planner that drives when neither --planner nor --compare is given (the option's
# own default is None, so that run() can tell a --planner given with --compare from none given)
DEFAULT_PLANNER = "irpred-risk"


def _shard(text: str) -> tuple[int, int]:
    i, sep, n = text.partition("/")
    try:
        shard = (int(i), int(n))
    except ValueError:
        raise argparse.ArgumentTypeError(f"--shard must read I/N, got {text!r}") from None
    if not sep or not 0 <= shard[0] < shard[1]:
        raise argparse.ArgumentTypeError(f"--shard I/N needs 0 <= I < N, got {text!r}")
    return shard


def _planners(text: str) -> list[str]:
    names = list(PLANNER_NAMES) if text == "all" else [p.strip() for p in text.split(",") if p.strip()]
    bad = [n for n in names if n not in PLANNER_NAMES]
    if bad or not names:
        raise argparse.ArgumentTypeError(f"unknown planner(s) {bad or [text]}; known: {', '.join(PLANNER_NAMES)}")
    return names


def _outcomes(text: str) -> tuple[str, ...]:
    """``--video-outcomes``: comma-separated episode outcomes, or ``all``."""
    names = list(OUTCOMES) if text.strip() == "all" else [o.strip() for o in text.split(",") if o.strip()]
    bad = [n for n in names if n not in OUTCOMES]
    if bad or not names:
        raise argparse.ArgumentTypeError(f"--video-outcomes: unknown outcome(s) {bad or [text]}; "
                                         f"known: {', '.join(OUTCOMES)}, all")
    return tuple(dict.fromkeys(names))


def _accelerations(text: str) -> tuple[float, ...]:
    """``--start-accelerations``: comma-separated finite numbers [m/s^2], or ``none``."""
    if text.strip().lower() == "none":
        return ()
    try:
        values = tuple(float(v) for v in text.split(",") if v.strip())
    except ValueError:
        raise argparse.ArgumentTypeError(f"--start-accelerations must be comma-separated numbers or 'none', "
                                         f"got {text!r}") from None
    if not values or not all(math.isfinite(v) for v in values):
        raise argparse.ArgumentTypeError(f"--start-accelerations must be finite numbers or 'none', got {text!r}")
    return values


def _format_accelerations(values: tuple[float, ...]) -> str:
    return ",".join(f"{v:g}" for v in values) if values else "none"


def _risk_overrides(items: list[str]) -> dict[str, Any]:
    """``--risk KEY=VALUE`` items -> RiskConfig overrides, each value parsed as its field's type (a bool
    as true/false, a number as float, the rest as text); the planners' RiskConfig validates them."""
    from irpred.cli import UsageError
    from irpred.risk.scoring import RiskConfig

    defaults = {f.name: getattr(RiskConfig(), f.name) for f in dataclasses.fields(RiskConfig)}
    out: dict[str, Any] = {}
    for item in items:
        key, sep, text = item.partition("=")
        key, text = key.strip(), text.strip()
        if not sep or not key or not text:
            raise UsageError(f"--risk must read KEY=VALUE, got {item!r}")
        if key not in defaults:
            raise UsageError(f"--risk: unknown RiskConfig field {key!r}; known: {', '.join(sorted(defaults))}")
        if key == "desired_speed":
            raise UsageError("--risk desired_speed: the drive configuration sets it (the env's lane speed)")
        default = defaults[key]
        value: Any = text
        if isinstance(default, bool):
            if text.lower() not in ("true", "false"):
                raise UsageError(f"--risk {key}: expected true or false, got {text!r}")
            value = text.lower() == "true"
        elif isinstance(default, (int, float)):
            try:
                value = float(text)
            except ValueError:
                raise UsageError(f"--risk {key}: expected a number, got {text!r}") from None
        out[key] = value
    return out


def _report(summary: dict[str, Any], json_path: Path | None, out_dir: Path | None,
            paired: list[dict[str, Any]] | None = None) -> None:
    from irpred.planning.evaluate import bar_plot, markdown_table, paired_table

    table = markdown_table(summary)
    if paired:
        table += "\nPaired on the same seeds (crashes: exact McNemar test; harm: other minus reference):\n\n"
        table += paired_table(paired)
    print(table, end="")
    if out_dir is not None:
        from irpred._atomic import atomic_write, replace_atomically

        # each beside its name, then moved there: a Ctrl-C or a full disk mid-write left a truncated
        # table or picture in place of the last run's before session 39
        atomic_write(out_dir / "table.md", lambda fh: fh.write(table.encode()))
        replace_atomically(out_dir / "comparison.png", lambda tmp: bar_plot(summary, tmp))
        print(f"wrote {out_dir / 'table.md'} and {out_dir / 'comparison.png'}")


def _check_distinct_destinations(destinations: list[tuple[str, Path]]) -> None:
    """Refuse (exit 2) two options that would write one file: ``--trace`` equal to ``--json`` appended
    the cycles to the results file, which the next episode overwrote (session 37)."""
    from irpred.cli import UsageError

    seen: dict[tuple[Any, ...], tuple[str, Path]] = {}
    for option, path in destinations:
        other = seen.setdefault(file_identity(path), (option, path))
        if other[0] != option:  # one option's own files: check_video_template tells them apart
            raise UsageError(f"{other[0]} {other[1]} and {option} {path} are the same file: give each its own")


# the keys every line of a --trace file has (irpred.planning.trace.cycle_record and EpisodeTracer's extras)
_TRACE_KEYS = frozenset({"seed", "planner", "t", "chosen"})


def _check_trace_file(path: str | Path, what: str) -> None:
    """``--trace FILE`` appends: an existing FILE must be a trace already (its first line one of its
    records). Any other file was appended to without a word before session 39: ``--trace r.json`` of
    a results file (or a checkpoint's .json) left it no longer valid JSON."""
    path = Path(path)
    try:
        with path.open("rb") as fh:
            first = fh.readline(1 << 20)
    except FileNotFoundError:
        return
    except OSError as err:
        raise ValueError(f"{what}: {path}: cannot read it ({err.strerror or err})") from None
    if not first.strip():
        return  # empty (a rule policy's run traces nothing)
    try:
        record = json.loads(first)
    except ValueError:
        record = None
    if not (isinstance(record, dict) and _TRACE_KEYS <= set(record)):
        raise ValueError(f"{what}: {path} exists and is not a trace (JSON Lines of planning cycles, as "
                         "--trace writes): it would be appended to; give a new file or an earlier trace")


def _check_out_dir_is_no_file_destination(out_dir: Path | None, destinations: list[tuple[str, Path]]) -> None:
    """Refuse (exit 2) an ``--out-dir`` that is, or lies under, a file another option writes: ``--json r
    --out-dir r`` drove every episode, wrote r, then failed "[Errno 17] File exists: 'r'" (exit 1) making
    the folder for table.md (session 39)."""
    from irpred.cli import UsageError

    if out_dir is None:
        return
    folder = out_dir.resolve()
    for option, path in destinations:
        target = path.resolve()
        if target == folder or target in folder.parents:
            raise UsageError(f"--out-dir {out_dir} and {option} {path}: the folder would be made where {option} "
                             "writes its file; give each its own place")


def _report_files(out_dir: Path | None) -> list[tuple[str, Path]]:
    return [] if out_dir is None else [("--out-dir", out_dir / "table.md"), ("--out-dir", out_dir / "comparison.png")]


def _check_merge_destination(out: Path, inputs: list[Path], config: dict[str, Any],
                             episodes: list[dict[str, Any]]) -> None:
    """``--merge ... --json OUT`` where OUT exists and is none of the inputs: written over only when it
    is a results file of the same settings whose every episode is among the merged ones (the file an
    earlier merge of the same, since grown, shards wrote: benches/closed_loop.sh run again); any other
    file is refused, exit 2 (its episodes were lost without a word before session 37)."""
    from irpred.cli import UsageError
    from irpred.planning.evaluate import merge_results, settings_differences

    if not out.exists() or any(file_identity(out) == file_identity(p) for p in inputs):
        return
    advice = "write the joined file elsewhere, or name it among the --merge files to join its episodes in"
    try:
        old_config, old_episodes = merge_results([out])
    except ValueError as err:
        raise UsageError(f"--json {out}: exists and is not a results file to replace ({err}); {advice}") from None
    differ = settings_differences(old_config, config)
    if differ:
        raise UsageError(f"--json {out}: exists and holds episodes driven with other settings "
                         f"({'; '.join(differ)}); {advice}")
    merged = {(e["planner"], e["env"], int(e["seed"])) for e in episodes}
    lost = [e for e in old_episodes if (e["planner"], e["env"], int(e["seed"])) not in merged]
    if lost:
        first = lost[0]
        raise UsageError(f"--json {out}: exists and holds {len(lost)} episode(s) the merged files do not (such as "
                         f"{first['planner']} / {first['env']} / seed {first['seed']}); {advice}")


# The options a --merge run reads (dest): every other one drives episodes, which --merge does not.
MERGE_OPTIONS = ("merge", "json", "out_dir", "print_summary", "quiet", "options_file")
# The parsed defaults of the drive options and their flags, filled in by `register` (a value other than
# its default means the option was given).
_DEFAULTS: dict[str, Any] = {}
_FLAGS: dict[str, str] = {}


def _check_merge_options(args: argparse.Namespace) -> None:
    """``--merge`` joins the files' episodes as they were driven: a driving option given with it
    (``--trace``, ``--video``, ``--env``, ``--planner``, ``--shard``, ``--risk``, ...) was ignored without
    a word before session 38 (no trace, no video, every environment's episodes). Refused, exit 2,
    unless it comes from ``--config FILE`` (a file of driving options shared with the shards' runs)."""
    from irpred.cli import UsageError, from_options_file

    def from_file_alone(dest: str) -> bool:
        # an append option (--risk) merges the file's list with the command line's: the value counts as
        # the file's only where it is the file's own (a command-line --risk beside a file's risk: was
        # let through, session 38's review)
        return from_options_file(args, dest) and getattr(args, dest) == args.options_file_values[dest]

    given = [_FLAGS[dest] for dest, default in _DEFAULTS.items()
             if dest not in MERGE_OPTIONS and getattr(args, dest, default) != default and not from_file_alone(dest)]
    if given:
        raise UsageError(f"{', '.join(given)} {'has' if len(given) == 1 else 'have'} no effect with --merge "
                         "(it joins the files' episodes as they were driven)")


def _planners_to_run(args: argparse.Namespace) -> list[str]:
    """``--compare`` or ``--planner`` (``DEFAULT_PLANNER`` when neither is given). Both on the command
    line, or both in the options file, is refused (exit 2: --planner was ignored without a word before
    session 37); one in the file and the other on the command line: the command line's."""
    from irpred.cli import OPTIONS_FILE, UsageError, from_options_file

    if args.compare is None or args.planner is None:
        return list(args.compare) if args.compare is not None else [args.planner or DEFAULT_PLANNER]
    planner_file, compare_file = from_options_file(args, "planner"), from_options_file(args, "compare")
    if planner_file == compare_file:
        where = f"{OPTIONS_FILE} {args.options_file}: " if planner_file else ""
        raise UsageError(f"{where}--planner {args.planner} and --compare {','.join(args.compare)}: give one "
                         "(--compare runs every planner it lists)")
    return [args.planner] if compare_file else list(args.compare)


def _check_risk(args: argparse.Namespace) -> dict[str, Any]:
    """The ``--risk`` overrides, validated before any episode (the planners build the same RiskConfig);
    an error the options file's items cause names the file."""
    from irpred.cli import OPTIONS_FILE, UsageError, from_options_file
    from irpred.planning.planner import planning_risk_config

    items = list(args.risk or [])
    # the file's items come first (cli._apply_options_file), the command line's after them
    n_file = len(args.options_file_values["risk"] or []) if from_options_file(args, "risk") else 0
    in_file = f"{OPTIONS_FILE} {args.options_file}: "
    command_line = _risk_overrides(items[n_file:])  # each item on its own: its errors are its own
    try:
        _risk_overrides(items[:n_file])
    except UsageError as err:
        raise UsageError(in_file + str(err)) from None
    risk = _risk_overrides(items)  # a key given twice: the command line's value
    if risk:
        try:
            planning_risk_config(**risk)
        except (ValueError, TypeError) as err:
            try:  # the command line's values alone are good: the file's made it fail
                planning_risk_config(**command_line)
                where = in_file if n_file else ""
            except (ValueError, TypeError):
                where = ""
            raise UsageError(f"{where}--risk: {err}") from None
    return risk


def run(args: argparse.Namespace) -> int:
    from irpred._argtypes import check_output_file, check_output_folder
    from irpred.cli import option_error
    from irpred.planning.evaluate import (
        merge_results,
        paired_comparisons,
        results_file_lock,
        run_episodes,
        shard_seeds,
        summarize,
        write_results,
    )

    # every destination before any work (a bad one failed after it, sessions 32 and 37)
    checks = [("out_dir", "--out-dir", check_output_folder), ("json", "--json", check_output_file)]
    if not args.merge:
        checks.append(("trace", "--trace", check_output_file))
        if args.trace is not None:
            checks.append(("trace", "--trace", _check_trace_file))
    for dest, option, check in checks:
        if getattr(args, dest) is not None:
            try:
                check(getattr(args, dest), option)
            except ValueError as err:
                raise option_error(args, dest, str(err)) from None
    if args.merge:
        _check_merge_options(args)
        if args.json is None:
            raise option_error(args, "merge", "--merge needs --json OUT for the joined file")
        missing = [p for p in args.merge if not p.is_file()]
        if missing:
            raise option_error(args, "merge", f"--merge: no such file(s): {', '.join(map(str, missing))}")
        _check_distinct_destinations([("--json", args.json), *_report_files(args.out_dir)])
        _check_out_dir_is_no_file_destination(args.out_dir, [("--json", args.json)])
        config, episodes = merge_results(args.merge)
        with results_file_lock(args.json):
            _check_merge_destination(args.json, list(args.merge), config, episodes)
            write_results(args.json, config, episodes)
        print(f"merged {len(episodes)} episodes into {args.json}")
        summary = summarize(episodes)
        _report(summary, args.json, args.out_dir, paired_comparisons(episodes))
        if args.print_summary:  # ignored with --merge before session 38
            print(json.dumps(summary, indent=1))
        return 0
    from irpred.planning.allocator import keep_freed_memory

    keep_freed_memory()  # the loop reuses its megabytes instead of page-faulting them in every cycle
    planners = _planners_to_run(args)
    if args.episodes < 1:
        raise option_error(args, "episodes", f"--episodes must be >= 1, got {args.episodes}")
    from irpred.data.generate import MAX_EPISODES

    if args.episodes > MAX_EPISODES:  # --episodes 1000000000 built a list of 1e9 seeds (tens of GB) first
        raise option_error(args, "episodes", f"--episodes must be <= {MAX_EPISODES:,}, got {args.episodes}")
    seeds = shard_seeds(list(range(args.seed, args.seed + args.episodes)), args.shard)
    if args.video_outcomes is not None and args.video is None:
        raise option_error(args, ("video_outcomes", "video"),
                           "--video-outcomes chooses which episodes --video records: give --video too")
    from irpred.planning.evaluate import check_video_template, video_path

    if args.video is not None:
        try:
            check_video_template(args.video, planners, seeds, "--video")
        except ValueError as err:
            raise option_error(args, "video", str(err)) from None
    destinations = [(option, path) for option, path in (("--json", args.json), ("--trace", args.trace))
                    if path is not None]
    if args.video is not None:
        destinations += [("--video", video_path(args.video, planner=p, env=args.env, seed=int(s), outcome=o))
                         for p in planners for s in seeds for o in OUTCOMES]
    _check_distinct_destinations(destinations + _report_files(args.out_dir))
    _check_out_dir_is_no_file_destination(args.out_dir, destinations)
    config = {"planners": planners, "env": args.env, "first_seed": args.seed, "episodes": args.episodes,
              "shard": None if args.shard is None else f"{args.shard[0]}/{args.shard[1]}",
              "lattice": args.lattice, "checkpoint": args.checkpoint, "max_duration_s": args.max_duration,
              "consistency_weight": args.consistency, "score_all": args.score_all,
              "followers": args.followers, "keep_clear": args.keep_clear == "on",
              "start_accelerations": list(args.start_accelerations), "cv_hedge": args.cv_hedge,
              "restart_hedge": args.restart_hedge, "compile_predictor": args.compile_predictor,
              "traffic": "built-in benchmark (HighwayConfig defaults)"}
    from irpred.planning.registry import DRIVE_HARM_FLOOR, DRIVE_SIDE_PASS, RULE_POLICIES

    # the lattice planners' harm floor (the environment's, or --risk harm_floor=X below), recorded on its own
    # (not in risk_overrides: a run with --risk harm_floor=0 drives as one of a file written before the floor
    # existed, which drove with none, evaluate._ABSENT_MEANS); None when only rule policies run, which use none
    lattice_run = any(p not in RULE_POLICIES for p in planners)
    config["harm_floor"] = DRIVE_HARM_FLOOR[args.env] if lattice_run else None
    # the same for the side-pass (the environment's unless --side-pass says otherwise)
    side_pass = DRIVE_SIDE_PASS[args.env] if args.side_pass is None else args.side_pass == "on"
    config["side_pass"] = side_pass if lattice_run else None
    if any(p.startswith("irpred-") for p in planners):
        # the weights, not only their path: a checkpoint retrained at the same path is another setting.
        # Not recorded when no irpred-* planner runs, which counts as None (evaluate._ABSENT_MEANS): such a
        # run resumed into or merged with a file that has a digest keeps it (evaluate.joined_config)
        from irpred.predictor import CheckpointError, checkpoint_sha256

        try:
            config["checkpoint_sha256"] = checkpoint_sha256(args.checkpoint)
        except (CheckpointError, OSError) as err:
            raise option_error(args, "checkpoint", f"--checkpoint: {err}") from None
    if not (args.consistency >= 0.0 and math.isfinite(args.consistency)):
        raise option_error(args, "consistency", f"--consistency must be finite and >= 0, got {args.consistency}")
    if not 0.0 <= args.cv_hedge < 1.0:
        raise option_error(args, "cv_hedge", f"--cv-hedge must lie in [0, 1), got {args.cv_hedge}")
    if not 0.0 <= args.restart_hedge < 1.0:
        raise option_error(args, "restart_hedge", f"--restart-hedge must lie in [0, 1), got {args.restart_hedge}")
    try:  # the lattice's limits, as the planners build it (|a| within the env's braking range)
        LatticeConfig.preset(args.lattice, max_acceleration=-DriveConfig().acceleration_range[0],
                             start_accelerations=args.start_accelerations)
    except PlanningError as err:
        raise option_error(args, ("start_accelerations", "lattice"), f"--start-accelerations: {err}") from None
    risk = _check_risk(args)
    if risk:
        if lattice_run and "harm_floor" in risk:
            config["harm_floor"] = float(risk["harm_floor"])
        recorded = {k: v for k, v in risk.items() if k != "harm_floor"}
        if recorded:
            config["risk_overrides"] = recorded
    build = {"lattice": args.lattice, "checkpoint": args.checkpoint, "num_threads": args.threads,
             "consistency_weight": args.consistency, "score_all": args.score_all,
             "ignore_followers": args.followers == "ignore", "keep_clear": args.keep_clear == "on",
             "start_accelerations": args.start_accelerations, "cv_hedge": args.cv_hedge,
             "restart_hedge": args.restart_hedge, "compile_predictor": args.compile_predictor,
             "side_pass": side_pass, **risk}
    if args.compile_predictor and not any(p.startswith("irpred-") for p in planners):
        raise option_error(args, "compile_predictor",
                           "--compile-predictor: only the irpred-* planners have a network to compile")

    def before_build(planner: str) -> None:
        if args.compile_predictor and planner.startswith("irpred-"):
            from tqdm import tqdm

            tqdm.write(f"compiling IR-Pred's forward for {planner} (torch.compile: 20-70 s) ...", file=sys.stderr)

    def on_video(path: Path) -> None:
        from tqdm import tqdm

        tqdm.write(f"wrote {path}")

    records = run_episodes(planners, args.env, seeds, out=args.json, config=config, progress=not args.quiet,
                           build=build, max_duration_s=args.max_duration, video=args.video,
                           video_outcomes=args.video_outcomes or OUTCOMES, trace=args.trace,
                           before_build=before_build, on_video=on_video)
    if args.json is not None:
        print(f"wrote {args.json}")
    if args.trace is not None:
        print(f"appended the cycles to {args.trace}")
    ran = [r for r in records if r["planner"] in planners and r["seed"] in set(seeds)]
    summary = summarize(ran)
    _report(summary, args.json, args.out_dir, paired_comparisons(ran))
    if args.print_summary:
        print(json.dumps(summary, indent=1))
    return 0


class _DefaultsFormatter(argparse.ArgumentDefaultsHelpFormatter):
    """Shows an option's default in its help, except where there is none to show (None: the option
    is off or its help says what happens without it)."""

    def _get_help_string(self, action: argparse.Action) -> str:
        if action.default is None:
            return action.help or ""
        return super()._get_help_string(action) or ""


def register(subparsers: Any) -> None:
    from irpred.cli import add_options_file

    p = subparsers.add_parser(
        "drive", help="drive highway-env in closed loop with a planner",
        description="Run seeded closed-loop highway-env episodes with the AV driven by a planner at 10 Hz "
                    "and the traffic by the simulator; write per-episode results as JSON.",
        formatter_class=_DefaultsFormatter)
    p.add_argument("--planner", choices=PLANNER_NAMES, default=None,
                   help=f"the AV's planner (default: {DEFAULT_PLANNER}; not with --compare)")
    p.add_argument("--compare", type=_planners, default=None, metavar="LIST",
                   help="comma-separated planners (or 'all') run on the same seeds; writes a table and a plot "
                        "(not with --planner; one in --config FILE and the other on the command line: the "
                        "command line's)")
    p.add_argument("--env", choices=ENV_NAMES, default="intersection-v0", help="the highway-env environment")
    p.add_argument("--episodes", type=int, default=10, help="number of seeds, from --seed on")
    p.add_argument("--seed", type=non_negative_int, default=1000,
                   help="first seed, >= 0 (seeds are the episode identities)")
    p.add_argument("--shard", type=_shard, default=None, metavar="I/N", help="run every N-th seed from the I-th")
    p.add_argument("--json", type=output_path, default=None,
                   help="results file (resumed when it exists, with the settings it was written with)")
    p.add_argument("--merge", type=Path, nargs="+", default=None, metavar="FILE",
                   help="join result files (shards) into --json instead of driving")
    p.add_argument("--out-dir", type=output_path, default=None, help="write table.md and comparison.png here")
    p.add_argument("--video", "--gif", dest="video", type=output_path, default=None, metavar="FILE",
                   help="record episodes as FILE: .gif, or .mp4 with the 'video' extra (pip install "
                        "\"irpred[video]\"); FILE may name {planner}, {env}, {seed} and {outcome} "
                        "(runs/{planner}_{seed}_{outcome}.mp4), and must name {planner} / {seed} when "
                        "several run; --gif is the same option")
    p.add_argument("--video-outcomes", type=_outcomes, default=None,
                   metavar="LIST", help="with --video: record only the episodes that end so (comma-separated: "
                                        "crashed, arrived, timed-out, or all; default: all)")
    p.add_argument("--trace", type=output_path, default=None, metavar="FILE",
                   help="append one JSON line per planning cycle: the chosen candidate, the best of the "
                        "lowest end speed (what stopping cost), candidates per validity level, the scored "
                        "agents (with --score-all every candidate has a cost)")
    p.add_argument("--lattice", choices=tuple(LATTICE_PRESETS), default=DRIVE_LATTICE,
                   help="candidate-set size (default: %(default)s, the evaluated setting)")
    p.add_argument("--checkpoint", default="reference", help="IR-Pred checkpoint for the irpred-* planners")
    p.add_argument("--consistency", type=float, default=DRIVE_CONSISTENCY, metavar="W",
                   help="weight per metre of the plan-consistency term (mean distance to the previous plan); "
                        "0 turns it off")
    p.add_argument("--followers", choices=("score", "ignore"),
                   default="ignore" if DRIVE_IGNORE_FOLLOWERS else "score",
                   help="'ignore' leaves the cars that follow the AV in its lane out of the scoring "
                        "(Planner(ignore_followers=True))")
    p.add_argument("--keep-clear", choices=("on", "off"), default="on" if DRIVE_KEEP_CLEAR else "off",
                   help="'on' keeps the junction's conflict area clear: a plan that ends inside it is chosen "
                        "only when no other is as valid (Planner(keep_clear=True); default: %(default)s)")
    p.add_argument("--side-pass", choices=("on", "off"), default=None,
                   help="'on' lets the lattice planners pass a standing car that has blocked the route for 5 s "
                        "on the other side of the road (Planner(side_pass=SidePassConfig()), a wider lattice "
                        "family 'side-pass'; default: the environment's, irpred.planning.registry.DRIVE_SIDE_PASS)")
    p.add_argument("--start-accelerations", type=_accelerations, metavar="LIST",
                   default=_format_accelerations(DRIVE_START_ACCELERATIONS),
                   help="comma-separated further start accelerations [m/s^2] of the lattice (built again "
                        "from each, besides the AV's current one; LatticeConfig.start_accelerations), or "
                        "'none' (a list that starts with a minus needs the = form: --start-accelerations=-3,0,2)")
    p.add_argument("--cv-hedge", type=float, default=DRIVE_CV_HEDGE, metavar="W",
                   help="probability share of a constant-velocity mode added to every agent's IR-Pred forecast "
                        "(Planner(cv_hedge=W)); 0 turns it off")
    p.add_argument("--restart-hedge", type=float, default=DRIVE_RESTART_HEDGE, metavar="W",
                   help="probability, for each car speeding up, of one more mode in which it keeps its "
                        "acceleration (Planner(restart_hedge=W)); 0 turns it off")
    p.add_argument("--risk", action="append", default=None, metavar="KEY=VALUE",
                   help="override a field of the lattice planners' RiskConfig (planning_risk_config), e.g. "
                        "--risk w_jerk=0.0005; repeatable; recorded in the JSON config as risk_overrides, except "
                        "harm_floor, recorded as harm_floor (without it the environment's floor, "
                        "irpred.planning.registry.DRIVE_HARM_FLOOR)")
    p.add_argument("--score-all", action=argparse.BooleanOptionalAction, default=False,
                   help="score every candidate each cycle (by default the risk-planners score only those "
                        "that can be chosen: the same choice, faster; --video then draws the rest faint)")
    p.add_argument("--compile-predictor", action=argparse.BooleanOptionalAction, default=False,
                   help="run IR-Pred's forward through torch.compile (about 1.5x faster on CPU after 20-70 s "
                        "of compiling at the start; not the evaluated setting: episodes differ from the eager "
                        "ones in the last bits)")
    p.add_argument("--max-duration", type=positive_float, default=30.0, help="episode time limit [s]")
    p.add_argument("--threads", type=thread_count, default=None,
                   help="risk-core threads, 1-256 (default: IRPRED_NUM_THREADS or CPUs)")
    p.add_argument("--print-summary", action=argparse.BooleanOptionalAction, default=False,
                   help="also print the summary as JSON")
    p.add_argument("--quiet", action=argparse.BooleanOptionalAction, default=False, help="no progress bar")
    add_options_file(p)
    p.set_defaults(func=run)
    defaults = vars(p.parse_args([]))  # each default as parsed (a string default through its type)
    for action in p._actions:
        if action.option_strings and action.dest in defaults and action.dest != "help":
            _DEFAULTS[action.dest] = defaults[action.dest]
            _FLAGS[action.dest] = action.option_strings[0]

"""IR-Pred benchmarks: inference latency of one scene and training throughput.

    python benches/bench_predictor.py latency  [--config reference] [--checkpoint PATH] [--threads 2] [--compile]
    python benches/bench_predictor.py train    [--config default] [--batch 32] [--steps 5] [--stage 1]

``latency``: one synthetic scene of 32 agents and the scene format's map cap (64 polylines x 20 points),
K = 6 joint modes, T = 50 steps; median / p90 wall time of the forward pass (``model(batch)``) and of the
full ``Predictor.predict`` call (collate + forward + world transform), after warm-up. Target: median
<= 15 ms on 2 CPU cores for the reference config. ``--compile`` times the same weights through
``torch.compile`` as well (``Predictor.compile``: the ``compiled_*`` figures, the compile time and the
eager / compiled ratios), each run timing both in turn.

``train``: samples per second of full training steps (forward, loss, backward, Adam) at batch 32, on
synthetic scenes of the same size, for stage 1 (no risk loss) or stage 2 (with the risk twin).
Prints one JSON line per run.
"""

from __future__ import annotations

import argparse
import json
import platform
import statistics
import time

import torch

from irpred._argtypes import non_negative_int, positive_int
from irpred.data.config import SceneConfig
from irpred.model import IRPred, LossConfig, load_config
from irpred.predictor import Predictor
from irpred.scene import collate_scenes
from irpred.training.losses import compute_loss
from irpred.training.synthetic import SyntheticScenes


def _scenes(count: int, agents: int, seed: int = 0) -> list:
    sc = SceneConfig()
    data = SyntheticScenes(count, seed=seed, num_agents=agents, num_polylines=sc.max_polylines,
                           polyline_points=sc.points_per_polyline)
    scenes = [data[i] for i in range(count)]
    for s in scenes:  # SyntheticScenes varies N in [agents/2, agents]: pad to exactly `agents` real ones
        assert s.num_agents <= agents
    return scenes


def latency(args: argparse.Namespace) -> dict[str, object]:
    torch.set_num_threads(args.threads)
    if args.checkpoint:
        predictor = Predictor.from_checkpoint(args.checkpoint)
        cfg = predictor.config.model
    else:
        cfg = load_config(args.config).model
        torch.manual_seed(0)
        predictor = Predictor(IRPred(cfg), load_config(args.config))
    # draw scenes until one has exactly 32 agents
    scene = next(s for s in _scenes(64, args.agents) if s.num_agents == args.agents)
    batch = collate_scenes([scene])
    model = predictor.model
    contenders = {"eager": predictor}
    compile_s = None
    if args.compile:  # the same weights through torch.compile, timed in turn with the eager ones
        t0 = time.perf_counter()
        contenders["compiled"] = Predictor(model, predictor.config).compile()
        compile_s = time.perf_counter() - t0
    fwd: dict[str, list[float]] = {k: [] for k in contenders}
    full: dict[str, list[float]] = {k: [] for k in contenders}
    with torch.inference_mode():
        for _ in range(args.warmup):
            for p in contenders.values():
                p.predict_batch(batch)
                p.predict([scene])
        for _ in range(args.runs):
            for name, p in contenders.items():
                t0 = time.perf_counter()
                out = p.predict_batch(batch)
                t1 = time.perf_counter()
                p.predict([scene])
                t2 = time.perf_counter()
                fwd[name].append((t1 - t0) * 1e3)
                full[name].append((t2 - t1) * 1e3)

    def q(xs: list[float], p: float) -> float:
        return sorted(xs)[min(len(xs) - 1, int(p * len(xs)))]

    report: dict[str, object] = {
        "bench": "latency", "config": args.checkpoint or args.config, "threads": args.threads,
        "agents": int(batch["agent_mask"].sum()), "polylines": int(batch["map_mask"].any(-1).sum()),
        "modes": int(out.mode_logits.shape[-1]), "steps": int(out.loc.shape[3]),
        "parameters": model.num_parameters()}
    for name in contenders:
        prefix = "" if name == "eager" else f"{name}_"
        report.update({
            f"{prefix}forward_ms_median": round(statistics.median(fwd[name]), 2),
            f"{prefix}forward_ms_p90": round(q(fwd[name], 0.9), 2),
            f"{prefix}predict_ms_median": round(statistics.median(full[name]), 2),
            f"{prefix}predict_ms_p90": round(q(full[name], 0.9), 2)})
    if compile_s is not None:
        report["compile_s"] = round(compile_s, 1)
        report["forward_speedup"] = round(statistics.median(fwd["eager"]) / statistics.median(fwd["compiled"]), 2)
        report["predict_speedup"] = round(statistics.median(full["eager"]) / statistics.median(full["compiled"]), 2)
    report.update({"runs": args.runs, "cpu": platform.processor() or platform.machine(), "torch": torch.__version__})
    return report


def throughput(args: argparse.Namespace) -> dict[str, object]:
    torch.set_num_threads(args.threads)
    exp = load_config(args.config)
    torch.manual_seed(0)
    model = IRPred(exp.model).train()
    opt = torch.optim.Adam(model.parameters(), lr=exp.train.lr, weight_decay=exp.train.weight_decay)
    batch = collate_scenes(_scenes(args.batch, args.agents, seed=1))
    loss_cfg = LossConfig(**{**exp.loss.__dict__, "use_risk": args.stage == 2})
    times = []
    for step in range(args.steps + 1):
        t0 = time.perf_counter()
        terms = compute_loss(model(batch), batch, loss_cfg, stage=args.stage, dt=exp.model.dt)
        opt.zero_grad(set_to_none=True)
        terms.total.backward()
        torch.nn.utils.clip_grad_norm_(model.parameters(), exp.train.grad_clip_norm)
        opt.step()
        if step:  # the first step is warm-up
            times.append(time.perf_counter() - t0)
    sec = statistics.median(times)
    return {"bench": "train", "config": args.config, "stage": args.stage, "threads": args.threads,
            "batch": args.batch, "agents_max": int(batch["agent_mask"].sum(-1).max()),
            "agents_mean": round(float(batch["agent_mask"].sum(-1).float().mean()), 1),
            "polylines": int(batch["map_mask"].any(-1).sum(-1).max()), "parameters": model.num_parameters(),
            "step_s_median": round(sec, 3), "samples_per_s": round(args.batch / sec, 1), "steps": args.steps,
            "torch": torch.__version__}


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = p.add_subparsers(dest="bench", required=True)
    lat = sub.add_parser("latency")
    lat.add_argument("--config", default="reference")
    lat.add_argument("--checkpoint", default=None)
    lat.add_argument("--threads", type=positive_int, default=2)
    lat.add_argument("--agents", type=positive_int, default=32)
    lat.add_argument("--runs", type=positive_int, default=200)
    lat.add_argument("--warmup", type=non_negative_int, default=20)
    lat.add_argument("--compile", action="store_true",
                     help="also time the same weights through torch.compile (Predictor.compile), in turn with "
                          "the eager ones, and print the ratios")
    lat.set_defaults(func=latency)
    tr = sub.add_parser("train")
    tr.add_argument("--config", default="default")
    tr.add_argument("--threads", type=positive_int, default=2)
    tr.add_argument("--batch", type=positive_int, default=32)
    tr.add_argument("--agents", type=positive_int, default=32)
    tr.add_argument("--steps", type=positive_int, default=5)
    tr.add_argument("--stage", type=int, default=1, choices=(1, 2))
    tr.set_defaults(func=throughput)
    args = p.parse_args()
    print(json.dumps(args.func(args)))


if __name__ == "__main__":
    main()

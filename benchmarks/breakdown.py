"""Where a Chronos ``select_action`` call (temporal ensembling) spends its time, stage by stage of alg.
inference, state only and state + one 480x640 camera, CPU preset and paper config; with --profile also
torch.profiler's top operators (CPU preset, state only).

Each timed ``select_action`` call is followed by one call of each stage on its own, through the policy's
public modules, on the inputs of that control step (``ChronosPolicy.last_step``): the tokenizer, one SSM
step, the condition, the IMLE generator, the bridge and a temporal ensemble as full as in a long episode.
'rest' is the call's total minus those stages: input checks, the AR(2) latent and glue.

    .venv/bin/python -m benchmarks.breakdown --profile
"""

from collections.abc import Callable
from time import perf_counter

import torch
from lerobot.policies.act.modeling_act import ACTTemporalEnsembler

from benchmarks import common
from lerobot_chronos.latent import init_latent
from lerobot_chronos.modeling_chronos import ChronosPolicy

BACKBONE = "  of which ResNet18"  # inside the tokenizer: not a stage of its own
REST = "rest (input checks, latent AR(2), glue)"


def stages(policy: ChronosPolicy, obs: dict[str, torch.Tensor]) -> dict[str, Callable[[], object]]:
    """Each stage of a temporal-ensembling ``select_action`` call as its own call, on the inputs of the
    policy's latest control step (alg. inference)."""
    model, cfg = policy.model, policy.config
    x, y = policy.last_step  # (1, d) each
    tokenizer_input = {k: obs[k][:, None] for k in cfg.input_features}  # (1, 1, ...): one step of an episode
    caches = model.ssm.alloc(1)
    z = init_latent((1, cfg.chunk_size, cfg.action_feature.shape[0])).z  # (1, H, A)
    c = model.condition(y, x)  # (1, d_c)
    q0 = model.generator(z, c)  # (1, H, A)
    chunk = model.refine(q0, x)  # (1, H, A)
    ensembler = ACTTemporalEnsembler(cfg.temporal_ensemble_coeff, cfg.chunk_size)
    for _ in range(cfg.chunk_size):  # as full as after H control steps
        ensembler.update(chunk)
    out = {
        "tokenizer (x_t)": lambda: model.tokenizer(tokenizer_input),
        "SSM step": lambda: model.ssm.step(x, caches),
        "condition c_t": lambda: model.condition(y, x),
        "IMLE generator": lambda: model.generator(z, c),
        f"bridge ({cfg.bridge_steps} field evals)": lambda: model.refine(q0, x),
        "temporal ensemble": lambda: ensembler.update(chunk),
    }
    if cfg.image_features:
        images = torch.cat([obs[k] for k in cfg.image_features])  # (n_cameras, 3, h, w)
        out[BACKBONE] = lambda: model.tokenizer.backbone(images)
    return out


def breakdown_row(with_image: bool, size: str, calls: int) -> dict:
    obs = common.observation(with_image)
    policy = common.make_chronos(with_image, size, queue=False)
    per_call: list[dict[str, float]] = []
    with torch.inference_mode():
        policy.select_action(dict(obs))  # warm-up
        policy.reset()
        for i in range(calls):
            start = perf_counter()
            policy.select_action(dict(obs))
            total = perf_counter() - start
            if i == 0:
                calls_of = stages(policy, obs)
                for stage in calls_of.values():  # warm-up
                    stage()
            times = {}
            for name, stage in calls_of.items():
                start = perf_counter()
                stage()
                times[name] = perf_counter() - start
            named = sum(t for name, t in times.items() if name != BACKBONE)
            per_call.append({**times, REST: total - named, "total": total})
    parts = {k: common.to_ms(common.median([c[k] for c in per_call])) for k in per_call[0]}
    return {"setting": "state+image" if with_image else "state", "config": size, "calls": calls, "median_ms": parts}


def operator_profile() -> str:
    """Top operators of select_action (CPU preset, state only), for a quick look."""
    from torch.profiler import ProfilerActivity, profile

    obs = common.observation(False)
    policy = common.make_chronos(False, "cpu", queue=False)
    with torch.inference_mode():
        for _ in range(5):
            policy.select_action(dict(obs))
        with profile(activities=[ProfilerActivity.CPU]) as prof:
            for _ in range(20):
                policy.select_action(dict(obs))
    return prof.key_averages().table(sort_by="self_cpu_time_total", row_limit=15)


def run(args) -> dict:
    common.log("breakdown of select_action")
    rows = []
    for with_image in (False, True):
        calls = args.breakdown_calls_image if with_image else args.breakdown_calls_state
        for size in ("cpu", "paper"):
            rows.append(breakdown_row(with_image, size, calls))
    results = {"breakdown": {"rows": rows}}
    if args.profile:
        results["profile"] = operator_profile()
    return results


def report(results: dict) -> list[str]:
    out = []
    if "breakdown" in results:
        out.append("## 5. Where a Chronos `select_action` call goes (temporal ensembling, medians per component)")
        out.append("")
        rows = results["breakdown"]["rows"]
        parts = list(rows[0]["median_ms"])
        for r in rows[1:]:
            parts += [p for p in r["median_ms"] if p not in parts]
        head = [f"{r['setting']}, {r['config']}" for r in rows]
        out.append("| component (ms) | " + " | ".join(head) + " |")
        out.append("|---|" + "---:|" * len(rows))
        for p in parts:
            out.append(f"| {p} | " + " | ".join(common.fmt(r["median_ms"].get(p), 2) for r in rows) + " |")
        out.append("")
    if "profile" in results:
        out.append("## Operator profile (CPU config, state only, 20 calls)")
        out.append("")
        out.append("```")
        out.append(results["profile"])
        out.append("```")
    return out


def add_arguments(p) -> None:
    p.add_argument("--breakdown-calls-state", type=int, default=30)
    p.add_argument("--breakdown-calls-image", type=int, default=5)
    p.add_argument("--profile", action="store_true", help="also print torch.profiler's top operators (with the breakdown)")


MEASUREMENT = common.Measurement("breakdown", add_arguments, run, report)


def main(argv: list[str] | None = None) -> None:
    common.main(__spec__.name, "Chronos select_action breakdown on CPU", __doc__.split("\n\n")[0], [MEASUREMENT], argv)


if __name__ == "__main__":
    main()

"""``select_action`` latency at batch 1, state only and state + one 480x640 camera, for Chronos (the CPU preset
and the paper-sized config; temporal ensembling and queue mode), ACT (temporal ensembling and its default
queue) and Diffusion Policy (its defaults), inside ``torch.inference_mode()`` as ``lerobot-eval`` calls them.

The candidates are interleaved round-robin over repeats, at each thread count in turn, and every ratio is
taken within one repeat (the machine may be shared).

    .venv/bin/python -m benchmarks.latency --settings state --skip-diffusion
"""

from dataclasses import dataclass, field
from time import perf_counter

import torch
from lerobot.policies.act.configuration_act import ACTConfig
from lerobot.policies.act.modeling_act import ACTPolicy

from benchmarks import common
from lerobot_chronos.configuration_chronos import ChronosConfig

LABELS = {
    "chronos_cpu_te": "Chronos CPU config, temporal ensembling (default)",
    "chronos_cpu_queue": "Chronos CPU config, queue (n_action_steps = 16)",
    "chronos_paper_te": "Chronos paper config, temporal ensembling (default)",
    "chronos_paper_queue": "Chronos paper config, queue (n_action_steps = 16)",
    "act_te": "ACT, temporal ensembling",
    "act_queue": "ACT, default queue",
    "diffusion": "Diffusion Policy, defaults",
}


def make_act(with_image: bool, ensemble: bool) -> ACTPolicy:
    mode = dict(n_action_steps=1, temporal_ensemble_coeff=0.01) if ensemble else {}
    cfg = ACTConfig(
        input_features=common.input_features(with_image),
        output_features=common.output_features(),
        device="cpu",
        pretrained_backbone_weights=None,
        **mode,
    )
    torch.manual_seed(0)
    return ACTPolicy(cfg).eval()


def make_diffusion(with_image: bool, inference_steps: int | None):
    try:
        from lerobot.policies.diffusion.configuration_diffusion import DiffusionConfig
        from lerobot.policies.diffusion.modeling_diffusion import DiffusionPolicy
    except ImportError as e:  # diffusers missing
        raise ImportError("Diffusion Policy needs `lerobot[diffusion]`: pip install -e '.[bench]'") from e
    cfg = DiffusionConfig(
        input_features=common.input_features(with_image),
        output_features=common.output_features(),
        device="cpu",
        pretrained_backbone_weights=None,
        num_inference_steps=inference_steps,
    )
    torch.manual_seed(0)
    return DiffusionPolicy(cfg).eval()


@dataclass
class Measured:
    """Per round-robin repeat: latencies of the generating calls, of the other calls, amortised per step."""

    gen: list[list[float]] = field(default_factory=list)
    other: list[list[float]] = field(default_factory=list)
    per_step: list[float] = field(default_factory=list)


@dataclass
class Candidate:
    key: str
    policy: object
    mode: str  # what a call does, for the report
    cycle: int  # control steps per chunk: 1 when every call generates, else n_action_steps
    calls_per_block: int
    repeats: int
    threads: list[int]
    results: dict[int, Measured] = field(default_factory=dict)

    def __post_init__(self):
        if self.cycle > 1 and not 1 <= self.calls_per_block <= self.cycle:
            raise ValueError(
                f"{self.key}: a block of {self.calls_per_block} calls must lie within one chunk of {self.cycle} steps"
            )


def run_block(candidate: Candidate, obs: dict, threads: int) -> None:
    """calls_per_block consecutive calls. Every call generates a chunk when cycle is 1; in queue modes the block
    starts a new episode (``reset()``), so its first call generates a chunk and the others pop from it."""
    if candidate.cycle > 1:
        candidate.policy.reset()
    times = []
    with torch.inference_mode():
        for _ in range(candidate.calls_per_block):
            batch = dict(obs)  # Diffusion pops / adds keys
            start = perf_counter()
            candidate.policy.select_action(batch)
            times.append(perf_counter() - start)
    gen, other = (times, []) if candidate.cycle == 1 else (times[:1], times[1:])
    # Amortised cost of one control step: one generating call per `cycle` steps, the rest cheap.
    per_step = (
        common.median(gen)
        if candidate.cycle == 1
        else (gen[0] + (candidate.cycle - 1) * common.median(other)) / candidate.cycle
    )
    m = candidate.results.setdefault(threads, Measured())
    m.gen.append(gen)
    m.other.append(other)
    m.per_step.append(per_step)


def warm_up(candidate: Candidate, obs: dict) -> None:
    """One generating call (Diffusion with a single denoising step), then reset."""
    policy = candidate.policy
    diffusion = getattr(policy, "diffusion", None)
    saved = None
    if diffusion is not None:
        saved, diffusion.num_inference_steps = diffusion.num_inference_steps, 1
    with torch.inference_mode():
        policy.reset()
        policy.select_action(dict(obs))
    if diffusion is not None:
        diffusion.num_inference_steps = saved
    policy.reset()


def candidates(with_image: bool, args) -> list[Candidate]:
    repeats = args.repeats_image if with_image else args.repeats_state
    te_calls = args.te_calls_image if with_image else args.te_calls_state
    q_calls = args.queue_calls
    threads = args.latency_threads
    chunk = ChronosConfig.chunk_size
    out = []
    for size in ("cpu", "paper"):
        out.append(Candidate(
            f"chronos_{size}_te", common.make_chronos(with_image, size, queue=False),
            f"every call: state token + SSM step + IMLE chunk (H={chunk}) + {ChronosConfig.bridge_steps} bridge"
            " steps + temporal ensemble", 1, te_calls, repeats, threads))
        out.append(Candidate(
            f"chronos_{size}_queue", common.make_chronos(with_image, size, queue=True),
            f"queue, n_action_steps={chunk}: every call makes the state token and steps the SSM; 1 call in {chunk}"
            " also makes the chunk", chunk, q_calls, repeats, threads))
    act_te = make_act(with_image, ensemble=True)
    out.append(Candidate(
        "act_te", act_te,
        f"n_action_steps=1, temporal_ensemble_coeff=0.01: every call predicts a {act_te.config.chunk_size}-step chunk",
        1, te_calls, repeats, threads))
    act_q = make_act(with_image, ensemble=False)
    out.append(Candidate(
        "act_queue", act_q,
        f"defaults (chunk_size={act_q.config.chunk_size}, n_action_steps={act_q.config.n_action_steps}): 1 call in"
        f" {act_q.config.n_action_steps} predicts a chunk, the others pop", act_q.config.n_action_steps, q_calls,
        repeats, threads))
    if not args.skip_diffusion:
        diff = make_diffusion(with_image, args.diffusion_inference_steps)
        steps = diff.diffusion.num_inference_steps
        out.append(Candidate(
            "diffusion", diff,
            f"defaults: 1 call in {diff.config.n_action_steps} runs {steps} {diff.config.noise_scheduler_type} denoising"
            f" steps of the U-Net (horizon {diff.config.horizon}, n_obs_steps {diff.config.n_obs_steps}), the others"
            " queue the observation and pop", diff.config.n_action_steps, q_calls, min(args.diffusion_repeats, repeats),
            threads[:1]))
    return out


def bench_setting(with_image: bool, args) -> dict:
    setting = "state+image" if with_image else "state"
    common.log(f"latency [{setting}]: building policies")
    obs = common.observation(with_image)
    policies = candidates(with_image, args)
    torch.set_num_threads(args.latency_threads[0])
    for c in policies:
        common.log(f"  warm-up {c.key}")
        warm_up(c, obs)
    for r in range(max(c.repeats for c in policies)):
        for threads in args.latency_threads:
            torch.set_num_threads(threads)
            for c in policies:
                if r < c.repeats and threads in c.threads:
                    run_block(c, obs, threads)
        common.log(f"  repeat {r + 1} done")
    torch.set_num_threads(args.threads)

    rows = []
    for threads in args.latency_threads:
        ref = next(c for c in policies if c.key == "chronos_cpu_te").results[threads]
        ref_gen = [common.median(g) for g in ref.gen]
        for c in policies:
            m = c.results.get(threads)
            if m is None:
                continue
            gen = [common.median(g) for g in m.gen]  # per repeat
            other = [common.median(o) for o in m.other if o]
            rows.append({
                "key": c.key,
                "threads": threads,
                "mode": c.mode,
                "params_m": round(common.n_params(c.policy), 2),
                "repeats": len(m.per_step),
                "calls_per_block": c.calls_per_block,
                "generating_call_ms": common.to_ms(common.median(gen)),
                "other_call_ms": common.to_ms(common.median(other)),
                "per_step_ms": common.to_ms(common.median(m.per_step)),
                "generating_call_vs_chronos_cpu_te": common.round_ratio(common.paired_ratio(gen, ref_gen)),
                "per_step_vs_chronos_cpu_te": common.round_ratio(common.paired_ratio(m.per_step, ref.per_step)),
                "raw_generating_call_s": m.gen,
                "raw_other_call_s": m.other,
                "raw_per_step_s": m.per_step,
            })
    return {"setting": setting, "rows": rows}


def run(args) -> dict:
    return {"latency": [bench_setting(s == "image", args) for s in args.settings]}


def report(results: dict) -> list[str]:
    out = []
    for section in results.get("latency", []):
        title = "state only (14 + 7 env)" if section["setting"] == "state" else "state + one 480x640 camera"
        out.append(f"## 1. `select_action` latency at batch 1, {title}, action 14")
        out.append("")
        out.append(
            "| policy | threads | params (M) | generating call (ms) | other calls (ms) | per control step (ms) | "
            "generating call / Chronos-CPU-TE | per step / Chronos-CPU-TE | repeats x calls |"
        )
        out.append("|---|---:|---:|---:|---:|---:|---:|---:|---:|")
        fmt = common.fmt
        for row in section["rows"]:
            out.append(
                f"| {LABELS[row['key']]} | {row['threads']} | {fmt(row['params_m'])} | {fmt(row['generating_call_ms'])} | "
                f"{fmt(row['other_call_ms'], 2)} | {fmt(row['per_step_ms'])} | "
                f"{fmt(row['generating_call_vs_chronos_cpu_te'], 2)}x | {fmt(row['per_step_vs_chronos_cpu_te'], 2)}x | "
                f"{row['repeats']} x {row['calls_per_block']} |"
            )
        out.append("")
    if results.get("latency"):
        out.append("What a row measures:")
        seen = set()
        for row in results["latency"][0]["rows"]:
            if row["key"] not in seen:
                seen.add(row["key"])
                out.append(f"- {LABELS[row['key']]}: {row['mode']}.")
        out.append("")
        out.append(
            "'generating call': latency of a call that produces a new chunk, i.e. the cost of a control step "
            "when a fresh chunk is needed (every call under temporal ensembling). 'other calls': latency of calls that pop a "
            "queued action (Chronos still makes the state token and steps its SSM on those). 'per control step': "
            "the amortised cost, (generating + (n_action_steps - 1) x other) / n_action_steps per repeat. In queue "
            "modes a repeat starts a new episode (`reset()`) and makes 'calls' calls: the first generates a chunk, "
            "the others pop from it. Each figure is the median within a repeat, then the "
            "median over repeats; ratios are the median over repeats of the ratio to Chronos-CPU-TE measured in the same repeat at the same thread count. Observations are "
            "random, already normalised and the same for every policy; the processor pipelines are not timed; "
            "random init, eval mode, `torch.inference_mode()`."
        )
        out.append("")
    return out


def add_arguments(p) -> None:
    p.add_argument("--latency-threads", type=int, nargs="+", default=[1, 2],
                   help="thread counts interleaved in section 1 (Diffusion runs at the first only)")
    p.add_argument("--settings", nargs="*", default=["state", "image"], choices=["state", "image"])
    p.add_argument("--repeats-state", type=int, default=10, help="round-robin repeats, state-only latency")
    p.add_argument("--repeats-image", type=int, default=5, help="round-robin repeats, image latency")
    p.add_argument("--te-calls-state", type=int, default=3, help="calls per repeat when every call generates")
    p.add_argument("--te-calls-image", type=int, default=2)
    p.add_argument("--queue-calls", type=int, default=3, help="calls per repeat in queue modes (1 generates)")
    p.add_argument("--diffusion-repeats", type=int, default=1,
                   help="Diffusion queue cycles per setting (a default generation is ~1-2 min on 2 cores)")
    p.add_argument("--diffusion-inference-steps", type=int, default=None,
                   help="override Diffusion's denoising steps (default: its config's, 100 DDPM)")
    p.add_argument("--skip-diffusion", action="store_true")


MEASUREMENT = common.Measurement("latency", add_arguments, run, report)


def main(argv: list[str] | None = None) -> None:
    common.main(__spec__.name, "Chronos vs ACT vs Diffusion Policy on CPU", __doc__.split("\n\n")[0], [MEASUREMENT], argv)


if __name__ == "__main__":
    main()

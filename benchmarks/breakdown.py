"""Where a Chronos ``select_action`` call (temporal ensembling) spends its time, stage by stage of alg.
inference, state only and state + one 480x640 camera, CPU preset and paper config; with --profile also
torch.profiler's top operators (CPU preset, state only).

The stages are timed inside real calls through Python's monitoring API (PEP 669, ``sys.monitoring``): only
the stages' functions report their start and return, and nothing of the policy is replaced. 'rest' is the
call's total minus the stages: input checks, the AR(2) latent and glue.

    .venv/bin/python -m benchmarks.breakdown --profile
"""

import inspect
import sys
from collections.abc import Callable
from time import perf_counter

import torch
from lerobot.policies.act.modeling_act import ACTTemporalEnsembler

from benchmarks import common
from lerobot_chronos.modeling_chronos import ChronosPolicy

INSIDE = "  of which "  # a part of the stage above it, e.g. the image backbone inside the tokenizer
REST = "rest (input checks, latent AR(2), glue)"


def stages(policy: ChronosPolicy) -> dict[str, Callable]:
    """The functions a temporal-ensembling ``select_action`` call runs once each, in order (alg. inference)."""
    model = policy.model
    out = {
        "tokenizer (x_t)": type(model.tokenizer).forward,
        "SSM step": type(model.ssm).step,
        "condition c_t": type(model.condition).forward,
        "IMLE generator": type(model.generator).forward,
        f"bridge ({policy.config.bridge_steps} field evals)": type(model).refine,
        "temporal ensemble": ACTTemporalEnsembler.update,
    }
    if model.tokenizer.backbone is not None:
        out[f"{INSIDE}the {model.tokenizer.backbone.name} backbone"] = type(model.tokenizer.backbone).forward
    return out


class StageTimer:
    """Wall time spent inside given functions while the ``with`` block runs, through ``sys.monitoring``: the
    functions' code objects (decorators unwrapped) raise PY_START / PY_RETURN events, nothing else does."""

    def __init__(self, functions: dict[str, Callable]):
        self.names = {inspect.unwrap(fn).__code__: name for name, fn in functions.items()}
        self.spent = dict.fromkeys(functions, 0.0)
        self._started: dict = {}

    def _start(self, code, offset) -> None:
        self._started[code] = perf_counter()

    def _return(self, code, offset, value) -> None:
        self.spent[self.names[code]] += perf_counter() - self._started.pop(code)

    def __enter__(self) -> "StageTimer":
        monitoring = sys.monitoring
        events = monitoring.events
        monitoring.use_tool_id(monitoring.PROFILER_ID, "benchmarks.breakdown")
        monitoring.register_callback(monitoring.PROFILER_ID, events.PY_START, self._start)
        monitoring.register_callback(monitoring.PROFILER_ID, events.PY_RETURN, self._return)
        for code in self.names:
            monitoring.set_local_events(monitoring.PROFILER_ID, code, events.PY_START | events.PY_RETURN)
        return self

    def __exit__(self, *exc) -> None:
        monitoring = sys.monitoring
        for code in self.names:
            monitoring.set_local_events(monitoring.PROFILER_ID, code, 0)
        monitoring.register_callback(monitoring.PROFILER_ID, monitoring.events.PY_START, None)
        monitoring.register_callback(monitoring.PROFILER_ID, monitoring.events.PY_RETURN, None)
        monitoring.free_tool_id(monitoring.PROFILER_ID)


def breakdown_row(with_image: bool, size: str, calls: int) -> dict:
    obs = common.observation(with_image)
    policy = common.make_chronos(with_image, size, queue=False)
    functions = stages(policy)
    per_call: list[dict[str, float]] = []
    with torch.inference_mode():
        policy.select_action(dict(obs))  # warm-up
        policy.reset()
        for _ in range(calls):
            with StageTimer(functions) as timer:
                start = perf_counter()
                policy.select_action(dict(obs))
                total = perf_counter() - start
            named = sum(t for name, t in timer.spent.items() if not name.startswith(INSIDE))
            per_call.append({**timer.spent, REST: total - named, "total": total})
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

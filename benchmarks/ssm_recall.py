"""Can the selective SSM alone carry a cue across a long stretch of identical tokens? The memory of the memory
tasks without the policy around it.

Each sequence opens with CUE_STEPS tokens of one of three classes, then ``gap`` tokens that are the same for every
class, then QUERY_STEPS tokens where a linear read-out of y_t must name the class (cross-entropy at those steps
only, as the policy's choice is scored only where the pads part). Tokens carry Gaussian noise (NOISE per
coordinate). ``lerobot_chronos.ssm.SelectiveSSM`` at ``CPU_PRESET``'s size is trained with gradients through the
whole sequence (AdamW, lr 1e-3, BATCH sequences per step); the report is the query accuracy over each block of 100
training steps, for each gap and each smallest initial step size ``dt_min`` (``ChronosConfig.ssm_dt_min``).

    .venv/bin/python -m benchmarks.ssm_recall --gaps 60 250 500 --dt-min 1e-3 1e-4 --steps 400
"""

import argparse
import time
from pathlib import Path

import torch
from torch import nn

from benchmarks.common import machine_info
from lerobot_chronos.presets import CPU_PRESET
from lerobot_chronos.ssm import SelectiveSSM

CUE_STEPS, QUERY_STEPS, CLASSES, NOISE, BATCH = 40, 10, 3, 0.1, 8
RESULTS = Path(__file__).parent / "results" / "ssm_recall.md"


def recall_accuracy(gap: int, dt_min: float, steps: int, d_model: int = CPU_PRESET["token_dim"],
                    n_layers: int = CPU_PRESET["ssm_layers"], seed: int = 0) -> list[float]:
    """Query accuracy of each training step on its own batch (before that step's update)."""
    torch.manual_seed(seed)
    length = CUE_STEPS + gap + QUERY_STEPS
    ssm = SelectiveSSM(d_model, n_layers, d_state=CPU_PRESET["ssm_state_dim"], expand=2, d_conv=4,
                       head_dim=CPU_PRESET["ssm_head_dim"], chunk_size=64, dt_min=dt_min)
    embed, read_out = nn.Embedding(CLASSES + 1, d_model), nn.Linear(d_model, CLASSES)  # the last id: the gap token
    optimizer = torch.optim.AdamW([*ssm.parameters(), *embed.parameters(), *read_out.parameters()], lr=1e-3)
    accuracy = []
    for _ in range(steps):
        label = torch.randint(0, CLASSES, (BATCH,))
        ids = torch.full((BATCH, length), CLASSES)
        ids[:, :CUE_STEPS] = label[:, None]
        tokens = embed(ids) + NOISE * torch.randn(BATCH, length, d_model)  # (b, l, d)
        logits = read_out(ssm(tokens)[:, -QUERY_STEPS:])  # (b, q, classes)
        loss = nn.functional.cross_entropy(logits.reshape(-1, CLASSES), label.repeat_interleave(QUERY_STEPS))
        optimizer.zero_grad()
        loss.backward()
        optimizer.step()
        accuracy.append(float((logits.argmax(-1) == label[:, None]).float().mean()))
    return accuracy


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--gaps", type=int, nargs="+", default=[60, 250, 500])
    parser.add_argument("--dt-min", type=float, nargs="+", default=[1e-3, 1e-4])
    parser.add_argument("--steps", type=int, default=400)
    args = parser.parse_args(argv)
    torch.set_num_threads(1)
    blocks = range(0, args.steps, 100)
    lines = ["| gap (steps) | dt_min | " + " | ".join(f"accuracy, steps {b + 1}-{min(b + 100, args.steps)}" for b in blocks)
             + " | seconds |", "|---:|---:|" + "---:|" * len(blocks) + "---:|"]
    for gap in args.gaps:
        for dt_min in args.dt_min:
            start = time.perf_counter()
            accuracy = recall_accuracy(gap, dt_min, args.steps)
            means = [sum(accuracy[b:b + 100]) / len(accuracy[b:b + 100]) for b in blocks]
            lines.append(f"| {gap} | {dt_min:g} | " + " | ".join(f"{m:.2f}" for m in means)
                         + f" | {time.perf_counter() - start:.0f} |")
            print(lines[-1], flush=True)
    info = machine_info(1)
    report = "\n".join([
        "# Recall across a gap: the selective SSM alone", "",
        f"`python -m benchmarks.ssm_recall --gaps {' '.join(map(str, args.gaps))} --dt-min "
        f"{' '.join(f'{d:g}' for d in args.dt_min)} --steps {args.steps}`; {info['cpu_model']}, 1 torch thread, "
        f"torch {info['torch']}. Chance: {1 / CLASSES:.2f}.", "", *lines, ""])
    RESULTS.write_text(report)
    print(f"wrote {RESULTS}")


if __name__ == "__main__":
    main()

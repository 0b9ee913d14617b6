"""CPU cost of Chronos beside LeRobot's ACT and Diffusion Policy, measured in one run on one machine.

Sections (each can be skipped with --skip, each also runs alone as its own module):
  1. ``select_action`` latency at batch 1, state only and state + one 480x640 camera, for Chronos
     (the CPU preset and the paper-sized config; temporal ensembling and queue mode), ACT (temporal
     ensembling and its default queue) and Diffusion Policy (its defaults)          benchmarks.latency
  2. Chronos latency at episode step t ~ 10 vs t ~ 2000 (must be flat: O(1) per step)  benchmarks.long_episode
  3. The parallel (SSD) scan vs the token-by-token loop over L = 400 tokens         benchmarks.scan
  4. Peak RSS growth and wall time of one whole-episode training step vs episode length L, one fresh
     process per L                                                                  benchmarks.training_memory
  5. Where a Chronos ``select_action`` call spends its time (per stage)             benchmarks.breakdown

The machine may be shared, so the candidates of a section are interleaved round-robin over repeats, and
the report gives medians and paired ratios (median over repeats of the ratio measured in the same
repeat), not absolute claims. Policies are randomly initialised (no download), in eval mode, and get
the same already-normalised observations directly (the processor pipelines are not timed), inside
``torch.inference_mode()`` as ``lerobot-eval`` calls them.

The report (markdown) goes to stdout, progress to stderr, and every number to --out (JSON):

    .venv/bin/python -m benchmarks.inference --profile --out benchmarks/results/inference_cpu.json \
        > benchmarks/results/inference_cpu.md
"""

from benchmarks import breakdown, common, latency, long_episode, scan, training_memory

TITLE = "Chronos vs ACT vs Diffusion Policy on CPU"
MEASUREMENTS = [m.MEASUREMENT for m in (latency, long_episode, scan, training_memory, breakdown)]


def main(argv: list[str] | None = None) -> None:
    common.main(__spec__.name, TITLE, __doc__.split("\n\n")[0], MEASUREMENTS, argv)


if __name__ == "__main__":
    main()

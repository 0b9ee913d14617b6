"""The parallel (SSD) scan vs the token-by-token loop over L = 400 tokens (forward only): the whole
``SelectiveSSM`` (``forward`` vs ``step`` x L) and the bare scan (``ssd_scan`` vs ``sequential_scan``).

    .venv/bin/python -m benchmarks.scan --scan-length 400 --scan-batches 1 8
"""

from time import perf_counter

import torch

from benchmarks import common
from lerobot_chronos.ssm import SelectiveSSM, sequential_scan, ssd_scan


def run(args) -> dict:
    cfg = common.chronos_config(False, args.scan_size, queue=False)
    length = args.scan_length
    torch.manual_seed(0)
    ssm = SelectiveSSM(
        d_model=cfg.token_dim, n_layers=cfg.ssm_layers, d_state=cfg.ssm_state_dim, expand=cfg.ssm_expand,
        d_conv=cfg.ssm_conv_width, head_dim=cfg.ssm_head_dim, chunk_size=cfg.ssm_scan_chunk_size,
    ).eval()
    heads, head_dim, d_state = ssm.blocks[0].mixer.n_heads, cfg.ssm_head_dim, cfg.ssm_state_dim
    common.log(f"scan: L={length}, batches {args.scan_batches}, {args.scan_repeats} repeats")

    def module_loop(x):
        caches = ssm.alloc(x.shape[0])
        ys = []
        for t in range(x.shape[1]):
            y, caches = ssm.step(x[:, t], caches)  # (b, d)
            ys.append(y)
        return torch.stack(ys, dim=1)  # (b, l, d)

    rows = []
    for b in args.scan_batches:
        g = torch.Generator().manual_seed(b)
        tokens = torch.randn(b, length, cfg.token_dim, generator=g)  # (b, l, d)
        xs = torch.randn(b, length, heads, head_dim, generator=g)  # (b, l, h, p)
        dt = torch.nn.functional.softplus(torch.randn(b, length, heads, generator=g) - 3)  # (b, l, h) > 0
        A = -torch.linspace(1.0, 16.0, heads)  # (h,)
        Bm = torch.randn(b, length, d_state, generator=g)  # (b, l, n)
        Cm = torch.randn(b, length, d_state, generator=g)  # (b, l, n)
        pairs = {
            "SelectiveSSM": (lambda: ssm(tokens), lambda: module_loop(tokens)),
            "raw scan": (
                lambda: ssd_scan(xs, dt, A, Bm, Cm, cfg.ssm_scan_chunk_size, backend="torch")[0],
                lambda: sequential_scan(xs, dt, A, Bm, Cm)[0],
            ),
        }
        with torch.inference_mode():
            for name, (parallel, loop) in pairs.items():
                diff = (parallel() - loop()).abs().max().item()  # also the warm-up
                t_par, t_loop = [], []
                for _ in range(args.scan_repeats):
                    for fn, sink in ((parallel, t_par), (loop, t_loop)):
                        start = perf_counter()
                        fn()
                        sink.append(perf_counter() - start)
                rows.append({
                    "what": name,
                    "batch": b,
                    "length": length,
                    "parallel_ms": common.to_ms(common.median(t_par)),
                    "loop_ms": common.to_ms(common.median(t_loop)),
                    "loop_over_parallel": common.round_ratio(common.paired_ratio(t_loop, t_par)),
                    "max_abs_diff": diff,
                })
    return {"scan": {
        "config": args.scan_size,
        "shapes": {"d_model": cfg.token_dim, "layers": cfg.ssm_layers, "heads": heads, "head_dim": head_dim,
                   "d_state": d_state, "scan_chunk": cfg.ssm_scan_chunk_size},
        "rows": rows,
    }}


def report(results: dict) -> list[str]:
    if "scan" not in results:
        return []
    s = results["scan"]
    sh = s["shapes"]
    fmt = common.fmt
    out = [
        f"## 3. Parallel scan vs token loop ({s['config']} config: d_model {sh['d_model']}, {sh['layers']} layers, "
        f"{sh['heads']} heads x {sh['head_dim']}, state {sh['d_state']}, scan chunk {sh['scan_chunk']}; forward only)",
        "",
        "| what | B | L | parallel (ms) | loop (ms) | loop / parallel | max abs diff |",
        "|---|---:|---:|---:|---:|---:|---:|",
    ]
    for row in s["rows"]:
        names = (
            ("`SelectiveSSM.forward`", "`SelectiveSSM.step` x L")
            if row["what"] == "SelectiveSSM"
            else ("`ssd_scan`", "`sequential_scan`")
        )
        out.append(
            f"| {names[0]} vs {names[1]} | {row['batch']} | {row['length']} | {fmt(row['parallel_ms'])} | "
            f"{fmt(row['loop_ms'])} | {fmt(row['loop_over_parallel'], 1)}x | {row['max_abs_diff']:.1e} |"
        )
    out.append("")
    return out


def add_arguments(p) -> None:
    p.add_argument("--scan-size", default="cpu", choices=list(common.CHRONOS_SIZES))
    p.add_argument("--scan-length", type=int, default=400)
    p.add_argument("--scan-batches", type=int, nargs="*", default=[1, 8])
    p.add_argument("--scan-repeats", type=int, default=5)


MEASUREMENT = common.Measurement("scan", add_arguments, run, report)


def main(argv: list[str] | None = None) -> None:
    common.main(__spec__.name, "Parallel scan vs token loop on CPU", __doc__.split("\n\n")[0], [MEASUREMENT], argv)


if __name__ == "__main__":
    main()

"""Causal full-history selective state-space memory S_theta (paper, Method, eqs.
ssm_selective_params, ssm_discretization_revised, ssm_recurrence_revised, causal_history_context).

A Mamba-2 style selective SSM with one scalar decay per head and one group of B/C, discretised with
the exact zero-order hold of eq. ssm_discretization_revised. Two ways to run the same recurrence:

- ``forward``: the whole sequence at once, as chunked matmuls (the SSD form, ``ssd_scan``). On CPU
  this is several times faster than a token loop (measured in ``docs/results.md``).
- ``step``: one token, O(1) in the history length, with an ``SSMCache`` passed in and returned.
  Its body ``_recurrence_step`` is also the body of ``sequential_scan``, the slow reference oracle.

Glossary (letters used in shapes and einsums -> paper symbols):
    b  batch
    l  time steps t = 1..L of the episode (eq. trajectory_loss_sum)
    d  d_model, width of the state token x_t (eq. token_general) and of the context y_t
    e  d_inner = expand * d_model, width of the scan input (see the first deviation below)
    h  heads; A is a scalar per head, A_h < 0 (A = A_h * I in eq. continuous_ssm_revised)
    p  head_dim, channels per head (e = h * p)
    n  d_state; B_t, C_t in R^n (eq. ssm_selective_params); the state h_t is (h, p, n)
    c  chunks of the SSD form; k, i, j  positions inside one chunk (k = chunk_size)
    dt    Delta_t > 0, one per head and token (eq. ssm_selective_params)
    a     Delta_t * A, the log of Abar_t = exp(Delta_t A) (eq. ssm_discretization_revised)
    w     Bbar_t / B_t = expm1(Delta_t A) / A, the zero-order-hold input weight
    state h_t of eq. ssm_recurrence_revised, shape (b, h, p, n)

Deviations from the paper's equations, with reasons:
- eq. ssm_recurrence_revised feeds the token x_t itself. As in Mamba-2, a mixer's input ``u``
  (b, l, d) is the layer-normed residual stream, and the scan input called ``x`` in the code
  (b, l, h, p) is a causal depthwise convolution (d_conv tokens, SiLU) of a linear projection of
  ``u``; Psi_theta of eq. ssm_selective_params reads the same causal window. Causality is kept
  (tested).
- the output of eq. ssm_recurrence_revised is gated by silu(z_t), RMS-normalised and projected
  back to d_model (Mamba-2's output path), and the mixers sit in pre-LN residual blocks with an
  MLP: a single linear recurrence would be too weak a memory.
- Mamba-1/2 discretise B with Euler, Bbar = Delta B. We use the exact zero-order hold of
  eq. ssm_discretization_revised instead, which for scalar A is closed form; it enters the scan only
  as a per-token scale w of the input, so the SSD matmul form is unchanged.
"""

from __future__ import annotations

import math
from typing import Literal, NamedTuple

import torch
import torch.nn.functional as F
from torch import Tensor, nn

try:  # Optional CUDA fast path for ``ssd_scan`` (same numbers; never used on CPU).
    from mamba_ssm.ops.triton.ssd_combined import mamba_chunk_scan_combined as _mamba_chunk_scan
except ImportError:  # mamba_ssm not installed, or built without its triton ops
    _mamba_chunk_scan = None

# Initial range of the step size Delta_t (log-uniform), as in Mamba; the lower end is a parameter of the
# mixer (ChronosConfig.ssm_dt_min), DT_MIN its default.
DT_MIN, DT_MAX = 1e-3, 1e-1
# Initial range of the decay rates -A_h (uniform), as in Mamba-2.
A_INIT_RANGE = (1.0, 16.0)


class SSMCache(NamedTuple):
    """Recurrent state of one ``Mamba2Mixer`` between two calls of ``step``."""

    conv_state: Tensor  # (b, conv_channels, d_conv - 1)  last inputs of the causal depthwise conv
    ssm_state: Tensor  # (b, h, p, n)  h_t of eq. ssm_recurrence_revised


# Discretisation and the scan: pure functions.


def zoh_input_weight(dt: Tensor, A: Tensor) -> Tensor:
    """Zero-order-hold input weight w = Bbar / B = expm1(Delta A) / A (eq. ssm_discretization_revised).

    For scalar A, int_0^Delta exp((Delta - r) A) dr = (exp(Delta A) - 1) / A.
    Boundary values: w -> Delta as Delta * A -> 0 (Mamba's Euler weight Delta B is the first-order
    term), and w -> 1 / |A| as Delta -> inf (the state saturates at the continuous fixed point).

    dt: (..., h) positive; A: (h,) negative. Returns (..., h).
    """
    return torch.expm1(dt * A) / A


def _recurrence_step(
    state: Tensor, x: Tensor, a: Tensor, w: Tensor, B: Tensor, C: Tensor
) -> tuple[Tensor, Tensor]:
    """One token of eq. ssm_recurrence_revised, without the D skip.

    h_t = exp(a_t) h_{t-1} + w_t B_t x_t,   y_t = C_t h_t.
    state (b, h, p, n), x (b, h, p), a and w (b, h), B and C (b, n). Returns y (b, h, p), h_t.
    """
    inject = (w[:, :, None] * x)[..., None] * B[:, None, None, :]  # (b, h, p, n)
    state = torch.exp(a)[:, :, None, None] * state + inject  # (b, h, p, n)
    y = torch.einsum("bhpn,bn->bhp", state, C)  # (b, h, p)
    return y, state


def sequential_scan(
    x: Tensor, dt: Tensor, A: Tensor, B: Tensor, C: Tensor, initial_state: Tensor | None = None
) -> tuple[Tensor, Tensor]:
    """Token-by-token reference for ``ssd_scan`` (same arguments and results, O(L) Python steps)."""
    b, l, h, p = x.shape
    n = B.shape[-1]
    state = x.new_zeros(b, h, p, n) if initial_state is None else initial_state
    a = dt * A  # (b, l, h)
    w = zoh_input_weight(dt, A)  # (b, l, h)
    ys = []
    for t in range(l):
        y_t, state = _recurrence_step(state, x[:, t], a[:, t], w[:, t], B[:, t], C[:, t])
        ys.append(y_t)
    return torch.stack(ys, dim=1), state  # (b, l, h, p), (b, h, p, n)


def _segsum(a: Tensor) -> Tensor:
    """S[..., i, j] = a[..., j+1] + ... + a[..., i] for i >= j (0 on the diagonal), -inf for i < j.

    exp(S) is the lower-triangular decay mask prod_{j<r<=i} Abar_r. Summing masked copies, rather
    than subtracting two cumsums, keeps long strongly decaying chunks exact in float32.
    a: (..., k) -> (..., k, k).
    """
    k = a.shape[-1]
    strict = torch.ones(k, k, dtype=torch.bool, device=a.device).tril(-1)  # (k, k) r > j
    terms = a[..., :, None].expand(*a.shape, k).masked_fill(~strict, 0.0)  # (..., r, j): a_r if r > j
    seg = terms.cumsum(dim=-2)  # (..., i, j) = sum_{j < r <= i} a_r
    causal = torch.ones(k, k, dtype=torch.bool, device=a.device).tril()  # (k, k) i >= j
    return seg.masked_fill(~causal, -math.inf)


def ssd_scan(
    x: Tensor,
    dt: Tensor,
    A: Tensor,
    B: Tensor,
    C: Tensor,
    chunk_size: int,
    initial_state: Tensor | None = None,
    *,
    backend: Literal["auto", "torch", "mamba_ssm"] = "auto",
) -> tuple[Tensor, Tensor]:
    """Selective scan of eq. ssm_recurrence_revised in the chunked matmul (SSD) form, without D.

    h_t = exp(Delta_t A) h_{t-1} + (expm1(Delta_t A) / A) B_t x_t,   y_t = C_t h_t,
    starting from h_0 = initial_state (zeros if None). Shapes: x (b, l, h, p); dt (b, l, h),
    already positive (after softplus); A (h,) negative; B, C (b, l, n), one group shared by all
    heads; initial_state (b, h, p, n). Returns y (b, l, h, p) and the final state h_L (b, h, p, n).

    Steps: 1. per chunk, y_diag = (C B^T * decay mask) (w x); 2. each chunk's own contribution to
    the state at its end; 3. states carried from chunk to chunk (a loop over l / chunk_size
    chunks); 4. y_off = C_i (decay to i) state entering the chunk. L need not be a multiple of
    chunk_size: the tail is padded with Delta A = 0 and zero input, which leaves the state unchanged.
    A sequence shorter than chunk_size is one chunk of its own length (no padding to compute).

    backend: "auto" uses mamba_ssm's triton kernel when it is installed and x is on CUDA, and this
    PyTorch code otherwise (always on CPU); "torch" and "mamba_ssm" force one.
    """
    if chunk_size < 1:
        raise ValueError(f"chunk_size must be >= 1, got {chunk_size}")
    if backend not in ("auto", "torch", "mamba_ssm"):
        raise ValueError(f"backend must be 'auto', 'torch' or 'mamba_ssm', got {backend!r}")
    if backend == "mamba_ssm" or (backend == "auto" and x.is_cuda and _mamba_chunk_scan is not None):
        return _ssd_scan_mamba_ssm(x, dt, A, B, C, chunk_size, initial_state)

    b, l, h, p = x.shape
    n = B.shape[-1]
    k = min(chunk_size, l)
    pad = (-l) % k
    c = (l + pad) // k
    a = F.pad(dt * A, (0, 0, 0, pad))  # (b, l + pad, h)  log Abar_t; 0 on padding: no decay
    xw = F.pad(x * zoh_input_weight(dt, A)[..., None], (0, 0, 0, 0, 0, pad))  # (b, l + pad, h, p)
    B = F.pad(B, (0, 0, 0, pad))  # (b, l + pad, n)
    C = F.pad(C, (0, 0, 0, pad))  # (b, l + pad, n)

    a = a.reshape(b, c, k, h).permute(0, 3, 1, 2)  # (b, h, c, k)
    xw = xw.reshape(b, c, k, h, p)  # (b, c, k, h, p)
    B = B.reshape(b, c, k, n)  # (b, c, k, n)
    C = C.reshape(b, c, k, n)  # (b, c, k, n)
    seg = _segsum(a)  # (b, h, c, i, j)
    a_cum = a.cumsum(dim=-1)  # (b, h, c, i)  log decay from the chunk's start to i inclusive

    # 1. Within a chunk: y_i = sum_{j <= i} (C_i . B_j) exp(sum_{j<r<=i} a_r) w_j x_j.
    CB = torch.einsum("bcin,bcjn->bcij", C, B)  # (b, c, i, j)
    y_diag = torch.einsum("bhcij,bcjhp->bcihp", CB[:, None] * torch.exp(seg), xw)  # (b, c, i, h, p)

    # 2. Each chunk's inputs, decayed to the chunk's last step.
    decay_to_end = torch.exp(seg[..., -1, :]).permute(0, 2, 3, 1)  # (b, c, j, h)
    chunk_states = torch.einsum("bcjn,bcjhp->bchpn", B, xw * decay_to_end[..., None])  # (b, c, h, p, n)

    # 3. States carried between chunks: state_{c+1} = Abar(whole chunk c) state_c + chunk_states_c.
    chunk_decay = torch.exp(a_cum[..., -1])  # (b, h, c)
    state = x.new_zeros(b, h, p, n) if initial_state is None else initial_state  # (b, h, p, n)
    entering = []
    for ci in range(c):
        entering.append(state)
        state = chunk_decay[:, :, ci, None, None] * state + chunk_states[:, ci]  # (b, h, p, n)
    entering = torch.stack(entering, dim=1)  # (b, c, h, p, n)

    # 4. The state entering each chunk, decayed to i and read out by C_i.
    decay_from_start = torch.exp(a_cum).permute(0, 2, 3, 1)  # (b, c, i, h)
    y_off = torch.einsum("bcin,bchpn->bcihp", C, entering) * decay_from_start[..., None]  # (b, c, i, h, p)

    y = (y_diag + y_off).reshape(b, c * k, h, p)[:, :l]  # (b, l, h, p)
    return y, state


def _ssd_scan_mamba_ssm(
    x: Tensor, dt: Tensor, A: Tensor, B: Tensor, C: Tensor, chunk_size: int, initial_state: Tensor | None
) -> tuple[Tensor, Tensor]:
    """``ssd_scan`` through mamba_ssm's triton kernel (CUDA only).

    The kernel injects Delta_t B_t x_t (Euler); feeding x_t * w_t / Delta_t = x_t expm1(Delta_t A) /
    (Delta_t A) makes it inject w_t B_t x_t, the zero-order hold of eq. ssm_discretization_revised.
    """
    if _mamba_chunk_scan is None:
        raise ImportError(
            "ssd_scan(backend='mamba_ssm') needs mamba_ssm's triton ops "
            "(`mamba_ssm.ops.triton.ssd_combined`); install `mamba-ssm` or use backend='torch'"
        )
    if not x.is_cuda:
        raise ValueError("ssd_scan(backend='mamba_ssm') runs on CUDA tensors only; use backend='torch'")
    x_in = x * (zoh_input_weight(dt, A) / dt)[..., None]  # (b, l, h, p)
    y, state = _mamba_chunk_scan(
        x_in,
        dt,
        A,
        B[:, :, None, :],  # (b, l, 1, n)  one group
        C[:, :, None, :],  # (b, l, 1, n)
        chunk_size,
        initial_states=initial_state,
        return_final_states=True,
    )
    return y, state  # (b, l, h, p), (b, h, p, n)


# Modules.


class Mamba2Mixer(nn.Module):
    """One selective SSM layer: Psi_theta of eq. ssm_selective_params, the ZOH scan, the output path.

    u (b, l, d) -> in_proj -> z (b, l, e) gate, [x, B, C] (b, l, e + 2n), dt_raw (b, l, h);
    [x, B, C] -> causal depthwise conv (d_conv) -> SiLU; Delta = softplus(dt_raw + dt_bias);
    A = -exp(A_log); y = scan(x) + D x; out_proj(RMSNorm(y * silu(z))).

    Head h starts with the time constant 1 / (Delta_h |A_h|) steps, Delta_h log-uniform in [dt_min, DT_MAX] and
    |A_h| uniform in A_INIT_RANGE: from under one step up to 1 / dt_min steps.
    """

    def __init__(
        self, d_model: int, d_state: int, expand: int, d_conv: int, head_dim: int, chunk_size: int,
        dt_min: float = DT_MIN,
    ):
        super().__init__()
        for name, value in [("d_model", d_model), ("d_state", d_state), ("expand", expand),
                            ("d_conv", d_conv), ("head_dim", head_dim), ("chunk_size", chunk_size)]:
            if value < 1:
                raise ValueError(f"{name} must be >= 1, got {value}")
        if not 0.0 < dt_min < DT_MAX:
            raise ValueError(f"dt_min must lie in (0, {DT_MAX}), got {dt_min}")
        d_inner = expand * d_model
        if d_inner % head_dim != 0:
            raise ValueError(
                f"d_inner = expand * d_model = {expand} * {d_model} = {d_inner} must be divisible by "
                f"head_dim = {head_dim}"
            )
        self.d_model, self.d_state, self.d_conv, self.chunk_size = d_model, d_state, d_conv, chunk_size
        self.d_inner, self.head_dim, self.dt_min = d_inner, head_dim, dt_min
        self.n_heads = d_inner // head_dim
        self.conv_channels = d_inner + 2 * d_state  # [x, B, C]

        self.in_proj = nn.Linear(d_model, d_inner + self.conv_channels + self.n_heads, bias=False)
        self.conv1d = nn.Conv1d(self.conv_channels, self.conv_channels, d_conv, groups=self.conv_channels)
        self.dt_bias = nn.Parameter(torch.empty(self.n_heads))
        self.A_log = nn.Parameter(torch.empty(self.n_heads))
        self.D = nn.Parameter(torch.empty(self.n_heads))
        self.norm = nn.RMSNorm(d_inner, eps=1e-5)
        self.out_proj = nn.Linear(d_inner, d_model, bias=False)
        self.reset_parameters()

    @torch.no_grad()
    def reset_parameters(self) -> None:
        nn.init.normal_(self.in_proj.weight, std=0.02)
        nn.init.normal_(self.out_proj.weight, std=0.02)
        bound = 1.0 / math.sqrt(self.d_conv)  # fan_in of a depthwise filter is d_conv
        nn.init.uniform_(self.conv1d.weight, -bound, bound)
        nn.init.uniform_(self.conv1d.bias, -bound, bound)
        # Delta = softplus(dt_bias) log-uniform in [dt_min, DT_MAX]; dt_bias = softplus^-1(Delta).
        dt = torch.exp(torch.empty(self.n_heads).uniform_(math.log(self.dt_min), math.log(DT_MAX)))
        self.dt_bias.copy_(dt + torch.log(-torch.expm1(-dt)))
        self.A_log.copy_(torch.log(torch.empty(self.n_heads).uniform_(*A_INIT_RANGE)))
        self.D.fill_(1.0)
        self.norm.reset_parameters()  # weight 1

    def _split(self, zxbcdt: Tensor) -> tuple[Tensor, Tensor, Tensor]:
        """(..., e + conv_channels + h) -> z (..., e), [x, B, C] (..., conv_channels), dt_raw (..., h)."""
        return torch.split(zxbcdt, [self.d_inner, self.conv_channels, self.n_heads], dim=-1)

    def _selective_params(self, xBC: Tensor, dt_raw: Tensor) -> tuple[Tensor, Tensor, Tensor, Tensor]:
        """Conv'd [x, B, C] (..., conv_channels), dt_raw (..., h)
        -> x (..., h, p), B and C (..., n), Delta = softplus(dt_raw + dt_bias) (..., h)."""
        x, B, C = torch.split(xBC, [self.d_inner, self.d_state, self.d_state], dim=-1)  # (..., e|n|n)
        x = x.reshape(*x.shape[:-1], self.n_heads, self.head_dim)  # (..., h, p)
        dt = F.softplus(dt_raw + self.dt_bias)  # (..., h)
        return x, B, C, dt

    def _output(self, y: Tensor, x: Tensor, z: Tensor) -> Tensor:
        """Scan output y (..., h, p) + D skip, gate silu(z) (..., e), RMSNorm, out_proj -> (..., d)."""
        y = y + self.D[:, None] * x  # (..., h, p)
        y = y.reshape(*y.shape[:-2], self.d_inner)  # (..., e)
        return self.out_proj(self.norm(y * F.silu(z)))  # (..., d)

    def forward(self, u: Tensor) -> Tensor:
        """(b, l, d) -> (b, l, d), the whole sequence through ``ssd_scan`` from a zero state."""
        z, xBC, dt_raw = self._split(self.in_proj(u))  # (b, l, e), (b, l, e + 2n), (b, l, h)
        xBC = self.conv1d(F.pad(xBC.transpose(1, 2), (self.d_conv - 1, 0)))  # (b, e + 2n, l) causal
        xBC = F.silu(xBC.transpose(1, 2))  # (b, l, e + 2n)
        x, B, C, dt = self._selective_params(xBC, dt_raw)  # (b, l, h, p), (b, l, n) x2, (b, l, h)
        A = -torch.exp(self.A_log)  # (h,)
        y, _ = ssd_scan(x, dt, A, B, C, self.chunk_size)  # (b, l, h, p)
        return self._output(y, x, z)

    def step(self, u: Tensor, cache: SSMCache) -> tuple[Tensor, SSMCache]:
        """One token (b, d) -> (b, d) and the next cache; ``cache`` is not modified."""
        z, xBC, dt_raw = self._split(self.in_proj(u))  # (b, e), (b, e + 2n), (b, h)
        window = torch.cat([cache.conv_state, xBC[:, :, None]], dim=-1)  # (b, e + 2n, d_conv)
        xBC = F.silu((window * self.conv1d.weight[:, 0, :]).sum(dim=-1) + self.conv1d.bias)  # (b, e + 2n)
        x, B, C, dt = self._selective_params(xBC, dt_raw)  # (b, h, p), (b, n) x2, (b, h)
        A = -torch.exp(self.A_log)  # (h,)
        y, ssm_state = _recurrence_step(cache.ssm_state, x, dt * A, zoh_input_weight(dt, A), B, C)
        return self._output(y, x, z), SSMCache(conv_state=window[:, :, 1:], ssm_state=ssm_state)

    def alloc_cache(self, batch: int, device=None, dtype=None) -> SSMCache:
        """Zero cache: the state before the first token, as ``forward`` assumes."""
        return SSMCache(
            conv_state=torch.zeros(batch, self.conv_channels, self.d_conv - 1, device=device, dtype=dtype),
            ssm_state=torch.zeros(batch, self.n_heads, self.head_dim, self.d_state, device=device, dtype=dtype),
        )


class _MLP(nn.Module):
    """Per-token d -> hidden -> d with GELU."""

    def __init__(self, d_model: int, hidden: int):
        super().__init__()
        self.fc1 = nn.Linear(d_model, hidden)
        self.fc2 = nn.Linear(hidden, d_model)

    def forward(self, x: Tensor) -> Tensor:
        return self.fc2(F.gelu(self.fc1(x)))


class _Block(nn.Module):
    """Pre-LN residual block: x + mixer(LN(x)), then + MLP(LN(.))."""

    def __init__(
        self, d_model: int, d_state: int, expand: int, d_conv: int, head_dim: int, chunk_size: int, dt_min: float
    ):
        super().__init__()
        self.norm_mixer = nn.LayerNorm(d_model)
        self.mixer = Mamba2Mixer(d_model, d_state, expand, d_conv, head_dim, chunk_size, dt_min)
        self.norm_mlp = nn.LayerNorm(d_model)
        # The MLP reuses `expand` as its width ratio, so a block has a single width knob.
        self.mlp = _MLP(d_model, expand * d_model)

    def forward(self, x: Tensor) -> Tensor:
        x = x + self.mixer(self.norm_mixer(x))  # (b, l, d)
        return x + self.mlp(self.norm_mlp(x))  # (b, l, d)

    def step(self, x: Tensor, cache: SSMCache) -> tuple[Tensor, SSMCache]:
        dx, cache = self.mixer.step(self.norm_mixer(x), cache)  # (b, d)
        x = x + dx
        return x + self.mlp(self.norm_mlp(x)), cache  # (b, d)


class SelectiveSSM(nn.Module):
    """Stack of pre-LN residual blocks (mixer then a small MLP, each pre-LN residual), final LayerNorm.

    S_theta of eq. policy_factorization: y_t = S_theta(x_{1:t}) (eq. causal_history_context).
    ``forward`` maps the whole token sequence at once (training, eq. trajectory_loss_sum, with
    gradients through the full recurrence, eq. full_temporal_gradient); ``step`` maps one token at
    deployment, O(1) per token, and gives the same y_t.
    """

    def __init__(
        self, d_model: int, n_layers: int, d_state: int, expand: int, d_conv: int, head_dim: int, chunk_size: int,
        dt_min: float = DT_MIN,
    ):
        super().__init__()
        if n_layers < 1:
            raise ValueError(f"n_layers must be >= 1, got {n_layers}")
        self.d_model, self.n_layers = d_model, n_layers
        self.blocks = nn.ModuleList(
            _Block(d_model, d_state, expand, d_conv, head_dim, chunk_size, dt_min) for _ in range(n_layers)
        )
        self.norm_out = nn.LayerNorm(d_model)
        self.reset_parameters()

    @torch.no_grad()
    def reset_parameters(self) -> None:
        for block in self.blocks:
            block.mixer.reset_parameters()
            for norm in (block.norm_mixer, block.norm_mlp):
                norm.reset_parameters()  # weight 1, bias 0
            nn.init.normal_(block.mlp.fc1.weight, std=0.02)
            nn.init.zeros_(block.mlp.fc1.bias)
            nn.init.zeros_(block.mlp.fc2.bias)
            # Projections into the residual stream are scaled by 1/sqrt(2 n_layers), as in GPT-2.
            std_residual = 0.02 / math.sqrt(2 * self.n_layers)
            nn.init.normal_(block.mixer.out_proj.weight, std=std_residual)
            nn.init.normal_(block.mlp.fc2.weight, std=std_residual)
        self.norm_out.reset_parameters()

    def forward(self, x: Tensor) -> Tensor:
        """Token sequence x (b, l, d) -> context y (b, l, d), from a zero state."""
        for block in self.blocks:
            x = block(x)  # (b, l, d)
        return self.norm_out(x)

    def alloc(self, batch: int, device=None, dtype=None) -> list[SSMCache]:
        """One zero ``SSMCache`` per layer; device and dtype default to the parameters'."""
        param = next(self.parameters())
        device = param.device if device is None else device
        dtype = param.dtype if dtype is None else dtype
        return [block.mixer.alloc_cache(batch, device, dtype) for block in self.blocks]

    def step(self, x: Tensor, caches: list[SSMCache]) -> tuple[Tensor, list[SSMCache]]:
        """One token x_t (b, d) -> y_t (b, d) and new caches (eq. ssm_recurrence_revised); inputs untouched."""
        if len(caches) != self.n_layers:
            raise ValueError(f"expected {self.n_layers} caches (one per layer), got {len(caches)}")
        new_caches = []
        for block, cache in zip(self.blocks, caches):
            x, cache = block.step(x, cache)  # (b, d)
            new_caches.append(cache)
        return self.norm_out(x), new_caches

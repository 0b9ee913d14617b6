"""Chronos policy (paper, eq. policy_factorization):

    x_t = phi(o_t, p_t)                      tokens.py        (eq. state_token)
    (h_t, y_t) = S(h_{t-1}, x_t)             ssm.py           (eq. ssm_recurrence_revised)
    c_t = Gamma(y_t, x_t)                    HistoryCondition (eq. condition_mlp)
    q_0 = G(z_t, c_t)                        imle.py          (eq. imle_generator)
    q_hat = B(q_0, x_t)                      bridge.py        (eq. symplectic_euler)

The ablations of the paper's ALOHA table swap the last two lines (``ChronosConfig.action_generator``,
``use_bridge``): q_0 = G(0, c_t) (regression), no bridge (q_hat = q_0), or a diffusion or flow-matching head that
generates the chunk from z_t and c_t (denoising.py).

Training: every sample is one whole episode (see ``episodes_from_windows``); the loss of eq. total_loss is
taken at every valid step (or, with ``ChronosConfig.head_loss_steps``, estimated from a random subset of them) and
back-propagated through the whole SSM graph (eq. full_temporal_gradient), with random draws keyed on the training
step and the sample (training_noise.py).
Deployment: the policy keeps, per batch row, the SSM caches, the AR(2) latent (eq. latent_ar2) and the
action queue or temporal ensemble, steps one token per control step and rebuilds all of it in ``reset()``.
The baselines without full history run the same network: ``ChronosConfig.markovian`` (eq. markov_policy) and
``ChronosConfig.history_window_frames`` (eq. window_policy), whose deployment keeps the tokens of the window's span
instead of the caches.
"""

import math
from collections import deque
from pathlib import Path
from typing import NamedTuple

import torch
from huggingface_hub import hf_hub_download
from huggingface_hub.errors import EntryNotFoundError
from lerobot.policies.act.modeling_act import ACTTemporalEnsembler
from lerobot.policies.pretrained import PreTrainedPolicy
from lerobot.utils.constants import ACTION
from safetensors import SafetensorError
from safetensors.torch import load_file
from torch import Tensor, nn

from lerobot_chronos.bridge import AccelerationField, integrate_bridge, noisy_bridge_state, target_acceleration
from lerobot_chronos.configuration_chronos import OBS_POINT_CLOUD, ChronosConfig
from lerobot_chronos.denoising import ChunkDenoiser, DiffusionHead, FlowMatchingHead
from lerobot_chronos.feature_cache import CACHE_COMMAND, FeatureCache, estimated_feature_statistics
from lerobot_chronos.hub_card import model_card
from lerobot_chronos.imle import ChunkGenerator, nearest_candidate, sample_candidates
from lerobot_chronos.latent import LatentState, init_latent, latent_ar2_step
from lerobot_chronos.processor_chronos import check_saved_processors
from lerobot_chronos.ssm import SelectiveSSM, SSMCache
from lerobot_chronos.tokens import StateTokenizer
from lerobot_chronos.training_noise import TrainingDraws, TrainingNoise

ACTION_IS_PAD = f"{ACTION}_is_pad"
SAMPLE_INDEX = "index"  # the dataset frame a training sample was drawn at
_HUB_KWARGS = ("force_download", "resume_download", "proxies", "token", "cache_dir", "local_files_only", "revision")


def episodes_from_windows(
    batch: dict[str, Tensor], keys: list[str], max_episode_length: int
) -> tuple[dict[str, Tensor], Tensor, Tensor]:
    """Shift each sample's whole episode to t = 0.

    The dataset returns, for every key, the window ``range(-T, T)`` around a sampled frame (the config's
    delta indices) with ``action_is_pad`` marking frames outside the episode. An episode of length L <= T
    occupies a contiguous un-padded span that starts after at least one pad; we gather that span.

    Returns:
        observations: key -> (B, T, ...), frame t of the episode at index t (padded past L).
        actions: (B, T, A).
        valid: (B, T) bool, True for t < L.
    """
    if ACTION_IS_PAD not in batch:
        raise ValueError(
            f"Chronos trains on whole episodes: the batch needs `{ACTION_IS_PAD}` from the dataset's episode "
            "window (delta indices range(-T, T)). Build the dataset with this config's delta indices."
        )
    is_pad = batch[ACTION_IS_PAD].bool()  # (B, 2T)
    window = (batch[ACTION].shape[0], 2 * max_episode_length)
    if tuple(is_pad.shape) != window:
        raise ValueError(
            f"`{ACTION_IS_PAD}` has shape {tuple(is_pad.shape)}; expected (B, 2 * max_episode_length) = {window}, "
            f"an episode window of {window[1]} frames for each of the batch's {window[0]} samples."
        )
    first = (~is_pad).int().argmax(dim=1)  # (B,) index of the episode's first frame in the window
    if bool((first == 0).any()):
        raise ValueError(
            f"An episode is longer than max_episode_length={max_episode_length}: its first frame lies outside "
            "the window. Raise --policy.max_episode_length to at least the longest episode."
        )
    lengths = (~is_pad).sum(dim=1)  # (B,)
    t = torch.arange(max_episode_length, device=is_pad.device)
    index = first[:, None] + t[None]  # (B, T) window index of episode frame t
    valid = t[None] < lengths[:, None]  # (B, T)

    def gather(x: Tensor) -> Tensor:
        idx = index.view(*index.shape, *([1] * (x.dim() - 2))).expand(-1, -1, *x.shape[2:])
        return torch.gather(x, 1, idx)  # (B, T, ...)

    observations = {k: gather(batch[k]) for k in keys}
    return observations, gather(batch[ACTION]), valid


def action_chunks(actions: Tensor, valid: Tensor, horizon: int) -> Tensor:
    """q*_t = [a_t, ..., a_{t+H-1}] (eq. expert_chunk) for every t: (B, T, A) -> (B, T, H, A).

    Rule past the episode end: the chunk is padded with the episode's last action (the expert holds its
    final command), so every chunk is a full, valid target and no chunk-level mask is needed.
    """
    last = valid.sum(dim=1).clamp(min=1) - 1  # (B,)
    t = torch.arange(actions.shape[1], device=actions.device)
    j = torch.arange(horizon, device=actions.device)
    index = torch.minimum(t[:, None] + j[None], last[:, None, None])  # (B, T, H)
    return torch.gather(actions, 1, index.flatten(1)[..., None].expand(-1, -1, actions.shape[-1])).unflatten(
        1, (actions.shape[1], horizon)
    )  # (B, T, H, A)


def window_context(ssm: nn.Module, x: Tensor, frames: int, stride: int, rows: Tensor, steps: Tensor) -> Tensor:
    """y_t of the window policy (eq. window_policy) at the steps ``steps`` of the episodes ``rows`` (both (m,)):
    ``ssm`` from the zero state over the tokens of the steps t - (k-1)s, ..., t - s, t (k = ``frames``,
    s = ``stride``), its output at t; x (B, T, d) -> (m, d).

    Frames before the episode start are skipped (``ChronosConfig.history_window_frames``): step t reads
    n = min(k, t // s + 1) frames. The steps are grouped by n, and each group runs as one batch of windows.
    """
    y = x.new_empty(len(steps), x.shape[-1])
    held = torch.clamp(steps // stride + 1, max=frames)  # (m,) n of each step
    for n in held.unique().tolist():
        group = (held == n).nonzero().flatten()  # (m_n,)
        index = steps[group, None] - stride * torch.arange(n - 1, -1, -1, device=x.device)  # (m_n, n) oldest first
        y[group] = ssm(x[rows[group, None], index])[:, -1]  # (m_n, n, d) -> (m_n, d), the output at t
    return y


class HistoryCondition(nn.Module):
    """Gamma_omega of eq. condition_mlp: c_t = LN(W_c [y_t ; x_t] + b_c)."""

    def __init__(self, token_dim: int, condition_dim: int):
        super().__init__()
        self.proj = nn.Linear(2 * token_dim, condition_dim)
        self.norm = nn.LayerNorm(condition_dim)

    def forward(self, y: Tensor, x: Tensor) -> Tensor:
        return self.norm(self.proj(torch.cat([y, x], dim=-1)))


class ChronosModel(nn.Module):
    """The network of eq. policy_factorization; all tensors are in normalised units.

    ``backbone_weights``: the frozen image backbone's initial weights (a torchvision/timm name, None for random),
    which ``ChronosPolicy`` leaves None when a checkpoint or a feature cache supplies them.
    """

    def __init__(self, config: ChronosConfig, backbone_weights: str | None):
        super().__init__()
        self.config = config
        action_dim = config.action_feature.shape[0]
        pc = config.point_cloud_feature
        self.tokenizer = StateTokenizer(
            vector_dims={k: f.shape[0] for k, f in config.vector_features.items()},
            image_keys=list(config.image_features),
            point_cloud_key=OBS_POINT_CLOUD if pc else None,
            point_cloud_shape=tuple(pc.shape) if pc else None,
            token_dim=config.token_dim,
            descriptor_dim=config.proprio_dim,
            backbone=config.vision_backbone,
            backbone_weights=backbone_weights,
            backbone_image_size=tuple(config.backbone_image_size),
            perception_chunk_size=config.perception_chunk_size,
            pointnet_widths=tuple(config.pointnet_dims),
        )
        self.ssm = SelectiveSSM(
            d_model=config.token_dim,
            n_layers=config.ssm_layers,
            d_state=config.ssm_state_dim,
            expand=config.ssm_expand,
            d_conv=config.ssm_conv_width,
            head_dim=config.ssm_head_dim,
            chunk_size=config.ssm_scan_chunk_size,
            dt_min=config.ssm_dt_min,
        )
        self.condition = HistoryCondition(config.token_dim, config.condition_dim)
        sizes = (action_dim, config.chunk_size, config.condition_dim, config.generator_dim, config.generator_blocks)
        if config.denoises:
            denoiser = ChunkDenoiser(*sizes)
            self.denoising_head = (
                DiffusionHead(denoiser, config.diffusion_train_timesteps)
                if config.action_generator == "diffusion"
                else FlowMatchingHead(denoiser)
            )
        else:
            self.generator = ChunkGenerator(*sizes)
        if config.use_bridge:
            self.field = AccelerationField(action_dim, config.chunk_size, config.token_dim, config.bridge_hidden_dim)

    def context(self, x: Tensor, at: tuple[Tensor, Tensor] | None = None) -> Tensor:
        """y = S(x) (B, T, d) over the whole episode from the zero state, causal; with ``markovian``, each step's
        token alone from the zero state (eq. markov_policy); with ``history_window_frames``, each step's window of
        k frames from the zero state (eq. window_policy, ``window_context``). ``at`` = (rows, steps), both (m,):
        y at those steps only, (m, d), for the steps the head's losses are taken at (the baselines then compute
        nothing else)."""
        cfg = self.config
        if at is None:
            grid = torch.cartesian_prod(torch.arange(x.shape[0]), torch.arange(x.shape[1])).to(x.device)
            return self.context(x, (grid[:, 0], grid[:, 1])).view_as(x)
        rows, steps = at
        if cfg.markovian:
            return self.ssm(x[rows, steps][:, None])[:, 0]  # (m, 1, d) -> (m, d)
        if cfg.history_window_frames is not None:
            return window_context(self.ssm, x, cfg.history_window_frames, cfg.history_window_stride, rows, steps)
        return self.ssm(x)[rows, steps]

    def refine(self, q0: Tensor, x: Tensor) -> Tensor:
        """B_psi(q_0, x_t): integrate the learned acceleration field from (q_0, v=0) (eq. symplectic_euler)."""
        return integrate_bridge(
            lambda q, v, s: self.field(q, v, s, x), q0, self.config.bridge_steps, self.config.bridge_time_grid
        )

    def prior(self, c: Tensor, z: Tensor | None) -> Tensor:
        """q_0 = G(z_t, c_t) (eq. inference_q0_ar2), (B, H, A); z = None feeds G the zero latent, the deterministic
        regression head of the ablations (``action_generator="regression"``)."""
        if z is None:
            z = c.new_zeros(c.shape[0], self.generator.horizon, self.generator.action_dim)  # (B, H, A)
        return self.generator(z, c)

    def act(self, c: Tensor, x: Tensor, z: Tensor | None) -> Tensor:
        """The executed chunk (B, H, A) from c_t, x_t and the latent z_t (None for regression): the bridge's
        q_hat = B(q_0, x_t), or q_0 itself without the bridge, or the denoising head's sample from z_t."""
        cfg = self.config
        if cfg.denoises:
            return self.denoising_head.sample(z, c, cfg.denoising_steps)
        q0 = self.prior(c, z)
        return self.refine(q0, x) if cfg.use_bridge else q0

    def loss(
        self,
        observations: dict[str, Tensor],
        chunks: Tensor,
        valid: Tensor,
        draws: TrainingDraws,
        image_features: dict[str, Tensor] | None = None,
    ) -> tuple[Tensor, dict]:
        """Eq. total_loss summed over every valid step of every episode (eq. trajectory_loss_sum), averaged; with
        ``ChronosConfig.head_loss_steps``, its unbiased estimate from a random subset of the valid steps.

        observations: key -> (B, T, ...); chunks: (B, T, H, A) expert chunks q*_t; valid: (B, T);
        draws: the steps whose head losses are taken, their weights and their random draws (training_noise.py);
        image_features: camera key -> cached F_t (B, T, M, d_f) for the cameras not in ``observations``.
        The tokenizer and the full-history SSM run over every step; y_t, c_t and the head's losses are taken at
        ``draws.steps`` only (the window and the Markovian baselines run their SSM for those steps alone), and each
        of those steps back-propagates through the whole history before it (eq. full_temporal_gradient), or through
        its window's frames alone with ``ChronosConfig.history_window_frames``.
        The ablations (``ChronosConfig.action_generator``, ``use_bridge``) replace L_IMLE by the regression loss
        d(G(0, c_t), q*_t), drop the bridge's terms, or take the denoising head's loss alone.
        """
        cfg = self.config
        x = self.tokenizer(observations, image_features)  # (B, T, d)
        rows, steps = (index[draws.steps] for index in valid.nonzero(as_tuple=True))  # (m,): the valid steps taken
        y_v = self.context(x, (rows, steps))  # (m, d), causal: padded steps after L do not reach valid outputs
        x_v, q_star = x[rows, steps], chunks[rows, steps]  # (m, d), (m, H, A)
        c_v = self.condition(y_v, x_v)  # (m, d_c)

        def expected(per_step: Tensor) -> Tensor:
            """The per-step losses (m,) weighted into the mean over all valid steps (eq. trajectory_loss_sum)."""
            return (draws.weights.to(per_step.dtype) * per_step).sum()

        if cfg.denoises:
            # The bridge's draws serve the denoising head: its noise, and s ~ U(0, 1) as its time.
            noise, u = draws.bridge_noise.to(c_v.dtype), draws.times.to(c_v.dtype)  # (m, H, A), (m,)
            loss_denoising = expected(self.denoising_head.loss(q_star, c_v, noise, u))
            return loss_denoising, {"loss_denoising": loss_denoising.item()}
        if cfg.action_generator == "imle":
            latents = draws.latents.to(c_v.dtype)  # (m, K, H, A)
            candidates = sample_candidates(self.generator, c_v, cfg.imle_samples, noise=latents)  # eq. imle_samples
            _, q0, distance = nearest_candidate(candidates, q_star, metric=cfg.imle_distance)  # eq. imle_nearest
            draw, prior_name = candidates[:, 0], "loss_imle"
        else:  # regression: the one deterministic candidate G(0, c_t), its distance to q*_t as the loss
            draw, prior_name = self.prior(c_v, None), "loss_regression"  # (m, H, A)
            _, q0, distance = nearest_candidate(draw[:, None], q_star, metric=cfg.imle_distance)
        loss_prior = expected(distance)  # eq. imle_objective_nearest for IMLE
        if not cfg.use_bridge:
            return loss_prior, {prior_name: loss_prior.item()}

        # Bridge from the chosen prior (eq. noisy_bridge, target_acc, acc_loss). q_0 is detached: the bridge
        # refines the prior, it does not train the generator.
        q0 = q0.detach()
        s, noise = draws.times.to(q0.dtype), draws.bridge_noise.to(q0.dtype)  # (m,), (m, H, A)
        q_s, v_s = noisy_bridge_state(q0, q_star, s, noise, cfg.bridge_sigma_max, cfg.bridge_noise_schedule)
        a_target = target_acceleration(q_s, v_s, s, q0, q_star, cfg.bridge_kp, cfg.bridge_kd)
        loss_acc = expected((self.field(q_s, v_s, s, x_v) - a_target).square().mean(dim=(1, 2)))

        # L_BC of eq. bc_loss on the integrated chunk q_hat. Deviation: the integration starts from the first
        # candidate, an unselected draw of G like the single sample used at deployment, not from the nearest
        # one (which is unknowable at deployment); detached so BC cannot collapse the generator's modes.
        q_hat = self.refine(draw.detach(), x_v)
        loss_bc = expected((q_hat - q_star).abs().mean(dim=(1, 2)))

        total = loss_prior + cfg.acc_loss_weight * loss_acc + cfg.bc_loss_weight * loss_bc
        info = {prior_name: loss_prior.item(), "loss_acc": loss_acc.item(), "loss_bc": loss_bc.item()}
        return total, info


class ControlStep(NamedTuple):
    """What one control step computed: the state token x_t (eq. state_token) and the history context y_t
    (eq. ssm_recurrence_revised), each (B, d)."""

    x: Tensor
    y: Tensor


class ChronosPolicy(PreTrainedPolicy):
    """LeRobot policy wrapper: whole-episode training, one-token-per-step deployment.

    Trained on a feature-cache dataset (feature_cache.py), the policy declares the cached cameras as its VISUAL
    inputs, takes its frozen backbone from the cache and reads F_t from it; deployed, it encodes raw images.
    The statistics of eq. feature_standardisation are buffers of the checkpoint, computed when the policy is created:
    over every cached frame, or, on a camera dataset without a cache (``dataset_meta`` from LeRobot's make_policy),
    estimated from a fixed sample of its frames (``feature_cache.estimated_feature_statistics``).
    ``backbone_from_checkpoint`` (set by ``from_pretrained``, which also serves ``lerobot-train --resume``) skips
    downloading pretrained backbone weights and estimating statistics that the checkpoint holds anyway.
    """

    config_class = ChronosConfig
    name = "chronos"

    def __init__(
        self, config: ChronosConfig, dataset_stats=None, dataset_meta=None, backbone_from_checkpoint=False, **kwargs
    ):
        super().__init__(config)
        self.feature_cache = FeatureCache.find(dataset_meta)
        if self.feature_cache is not None:
            self.feature_cache.check(config, dataset_meta)
            # A cache dataset has no camera columns: its cameras become inputs here, so the checkpoint's config
            # asks for raw images at deployment.
            config.input_features = {**self.feature_cache.camera_features(), **config.input_features}
        config.validate_features()
        weights_supplied = backbone_from_checkpoint or self.feature_cache is not None
        backbone_weights = None if weights_supplied else config.pretrained_backbone_weights
        self.model = ChronosModel(config, backbone_weights=backbone_weights)
        estimate = config.standardize_image_features and bool(config.image_features) and dataset_meta is not None
        if self.feature_cache is not None:
            self.feature_cache.load_backbone(self.model.tokenizer.backbone)
            if config.standardize_image_features:  # eq. feature_standardisation, over every cached frame
                for key in self.feature_cache.manifest.cameras:
                    mean, std = self.feature_cache.feature_statistics(key)
                    adapter = self.model.tokenizer.image_adapter(key)
                    adapter.set_feature_statistics(mean, std, self.feature_cache.manifest.total_frames)
        elif estimate and not backbone_from_checkpoint:
            # eq. feature_standardisation over a fixed sample of the frames; a checkpoint (from_pretrained, and so
            # lerobot-train --resume) loads its own after __init__
            statistics, frames = estimated_feature_statistics(config, dataset_meta, self.model.tokenizer.backbone)
            for key, (mean, std) in statistics.items():
                self.model.tokenizer.image_adapter(key).set_feature_statistics(mean, std, frames)
        self.training_noise = TrainingNoise()  # after the model: its seed draw leaves the initial weights unchanged
        self.reset()

    # --- LeRobot API ---------------------------------------------------------------------------------

    def get_optim_params(self):
        return [p for p in self.parameters() if p.requires_grad]

    def reset(self):
        """Clear every piece of rollout state: SSM caches or the window's tokens, AR(2) latent, action queue /
        ensemble."""
        self._caches: list[SSMCache] | None = None
        span = self.config.history_window_span
        self._window: deque[Tensor] | None = None if span is None else deque(maxlen=span)  # x of the last span steps
        self._latent: LatentState | None = None
        self._batch_size: int | None = None
        self._last_step: ControlStep | None = None
        self._last_chunk: Tensor | None = None
        self._action_queue: deque[Tensor] = deque(maxlen=self.config.n_action_steps)
        self._ensembler = (
            ACTTemporalEnsembler(self.config.temporal_ensemble_coeff, self.config.chunk_size)
            if self.config.temporal_ensemble_coeff is not None
            else None
        )

    def forward(self, batch: dict[str, Tensor]) -> tuple[Tensor, dict]:
        cached = list(self.feature_cache.manifest.cameras) if self.feature_cache is not None else []
        keys = [k for k in self._input_keys() if k not in cached]
        self._check_inputs(batch, [*keys, ACTION], leading_dims=2)
        if self.config.standardize_image_features:
            unset = [k for k in self.config.image_features if not self.model.tokenizer.image_adapter(k).statistics_frames]
            if unset:
                raise ValueError(
                    f"Chronos standardises the frozen features of {unset} with their statistics over the training "
                    f"frames (eq. feature_standardisation), computed when the policy is created on its dataset: "
                    f"ChronosPolicy(config, dataset_meta=<the dataset's LeRobotDatasetMetadata>), as lerobot-train "
                    f"does, from a sample of its frames, or from its feature cache ({CACHE_COMMAND}) over every frame; "
                    "or train without them: standardize_image_features=False."
                )
        observations, actions, valid = episodes_from_windows(batch, keys, self.config.max_episode_length)
        chunks = action_chunks(actions, valid, self.config.chunk_size)
        image_features = {}
        if cached:
            if "episode_index" not in batch:
                raise KeyError("Training on a feature cache needs the dataset's `episode_index` in the batch.")
            episodes = batch["episode_index"].reshape(-1).cpu()  # (B,)
            cached_features = self.feature_cache.episode_features(episodes, valid.shape[1])
            image_features = {k: v.to(actions.device) for k, v in cached_features.items()}
        if SAMPLE_INDEX not in batch:
            raise KeyError(
                f"Chronos keys its training draws on each sample's dataset frame `{SAMPLE_INDEX}`, which a "
                f"LeRobotDataset item carries; the batch has {sorted(batch)}."
            )
        cfg = self.config
        draws = self.training_noise.draw(
            batch[SAMPLE_INDEX].reshape(-1),
            valid.sum(dim=1),
            cfg.imle_samples,
            cfg.chunk_size,
            actions.shape[-1],
            cfg.head_loss_steps,
        )
        if self.training:
            self.training_noise.advance()
        return self.model.loss(observations, chunks, valid, draws, image_features)

    @torch.no_grad()
    def predict_action_chunk(self, batch: dict[str, Tensor], noise: Tensor | None = None) -> Tensor:
        """Consume this control step's observation (advancing the SSM and the latent) and return the refined
        chunk q_hat (B, H, A). ``noise`` replaces the AR(2) innovation epsilon_t (eq. latent_ar2)."""
        x, y = self._observe(batch, noise)
        return self._generate(x, y, noise)

    @torch.no_grad()
    def select_action(self, batch: dict[str, Tensor], noise: Tensor | None = None) -> Tensor:
        """One control step (alg. inference): the SSM always consumes the observation; a new chunk is generated
        every step (temporal ensembling) or when the queue of n_action_steps actions is empty."""
        x, y = self._observe(batch, noise)
        if self._ensembler is not None:
            return self._ensembler.update(self._generate(x, y, noise))
        if not self._action_queue:
            chunk = self._generate(x, y, noise)  # (B, H, A)
            self._action_queue.extend(chunk[:, : self.config.n_action_steps].transpose(0, 1))
        return self._action_queue.popleft()

    @property
    def last_step(self) -> ControlStep | None:
        """x_t and y_t of the latest control step (``select_action`` / ``predict_action_chunk``), None after
        ``reset()``: what an analysis of the memory reads, e.g. at aliased moments."""
        return self._last_step

    @property
    def ssm_state(self) -> list[SSMCache] | None:
        """Every SSM layer's recurrent state (conv inputs, h_t) after the latest control step, None after
        ``reset()`` and with a history window (which restarts from the zero state at every step): what a check of
        long rollouts reads (benchmarks/long_rollout.py)."""
        return self._caches

    @property
    def last_chunk(self) -> Tensor | None:
        """The latest generated chunk (B, H, A) in normalised units, None after ``reset()``: a new tensor whenever a
        chunk is generated (every control step with temporal ensembling, when the queue runs empty otherwise); what
        the chunk-boundary jump of ``lerobot_chronos.smoothness`` compares."""
        return self._last_chunk

    # --- Deployment internals --------------------------------------------------------------------------

    def _observe(self, batch: dict[str, Tensor], noise: Tensor | None = None) -> tuple[Tensor, Tensor]:
        """x_t = phi(o_t, p_t) and (h_t, y_t) = S.step(h_{t-1}, x_t) for one control step (h_{t-1} stays the zero
        state with ``markovian``); with ``history_window_frames``, y_t = S(x_{t-(k-1)s}, ..., x_{t-s}, x_t) from the
        zero state over the frames that exist, as ``window_context`` in training (eq. window_policy).

        The observation, the batch size and ``noise`` (the step's eps_t, used by ``_generate``) are checked and
        the token computed before any rollout state changes: a rejected call leaves the rollout as it was.
        """
        keys = self._input_keys()
        batch_size = self._check_inputs(batch, keys, leading_dims=1)[0]
        if self._batch_size is not None and batch_size != self._batch_size:
            raise ValueError(
                f"Batch size changed from {self._batch_size} to {batch_size} during a rollout; call reset() "
                "before starting new episodes."
            )
        if noise is not None:
            self._check_noise(noise, batch_size)
        x = self.model.tokenizer({k: batch[k][:, None] for k in keys})[:, 0]  # (B, d)
        cfg = self.config
        if self._window is not None:
            self._window.append(x)  # the tokens of steps max(0, t - (k-1)s), ..., t
            frames = list(self._window)[:: -cfg.history_window_stride][: cfg.history_window_frames][::-1]  # t-(n-1)s, .., t
            y = self.model.ssm(torch.stack(frames, dim=1))[:, -1]  # (B, n, d) oldest frame first -> (B, d)
        else:
            caches = self._caches if self._caches is not None else self.model.ssm.alloc(batch_size, device=x.device)
            y, stepped = self.model.ssm.step(x, caches)  # (B, d)
            self._caches = caches if cfg.markovian else stepped
        self._batch_size = batch_size
        self._last_step = ControlStep(x, y)
        return x, y

    def _generate(self, x: Tensor, y: Tensor, noise: Tensor | None) -> Tensor:
        """q_0 = G(z_t, Gamma(y_t, x_t)) with the AR(2) latent, then the bridge (eq. inference_q0_ar2), or the
        ablation's chunk (``ChronosModel.act``); the regression head draws no latent."""
        c = self.model.condition(y, x)  # (B, d_c)
        z = None
        if self.config.draws_latent:
            shape = (x.shape[0], self.config.chunk_size, self.config.action_feature.shape[0])
            if self._latent is None:
                self._latent = init_latent(shape, device=x.device, dtype=x.dtype)
            self._latent = latent_ar2_step(self._latent, self.config.latent_alpha, self.config.latent_theta, noise=noise)
            z = self._latent.z
        elif noise is not None:
            raise ValueError(
                "action_generator='regression' is deterministic and draws no latent: call select_action / "
                "predict_action_chunk without `noise`."
            )
        self._last_chunk = self.model.act(c, x, z)  # (B, H, A)
        return self._last_chunk

    # --- Input checks -------------------------------------------------------------------------------------

    def _input_keys(self) -> list[str]:
        return list(self.config.input_features)

    def _check_inputs(self, batch: dict[str, Tensor], keys: list[str], leading_dims: int) -> tuple[int, ...]:
        """Clear errors instead of silent wrong answers: missing keys, non-tensors, wrong dtypes and shapes,
        empty or mismatched batches, NaN/inf. Keys the policy does not use (``task``, ``index``, ...) are
        ignored. Returns the leading shape every checked key shares: (B,) or (B, T)."""
        missing = [k for k in keys if k not in batch]
        if missing:
            cameras = [k for k in missing if k in self.config.image_features]
            hint = (
                f" The policy was trained with the cameras {cameras}: give their images as (B, 3, H, W) floats in "
                "[0, 1]."
                if cameras
                else ""
            )
            raise KeyError(f"Chronos expects the features {missing} in the batch; it has {sorted(batch)}.{hint}")
        features = {**self.config.input_features, **self.config.output_features}
        dtype = self.model.tokenizer.fuse.weight.dtype
        layout = "(B, T, ...)" if leading_dims == 2 else "(B, ...)"
        leading: tuple[int, ...] | None = None
        for key in keys:
            value, expected = batch[key], tuple(features[key].shape)
            if not isinstance(value, Tensor):
                raise ValueError(
                    f"`{key}` is a {type(value).__name__}; expected a torch.Tensor {layout} (the policy's "
                    "preprocessor converts observations, or use torch.as_tensor)."
                )
            if key in self.config.image_features:
                self._check_images(key, value, leading_dims)
            elif value.dim() != leading_dims + len(expected) or tuple(value.shape[leading_dims:]) != expected:
                raise ValueError(
                    f"`{key}` has shape {tuple(value.shape)}; expected {layout} with trailing shape {expected}."
                )
            if value.dtype != dtype:
                raise ValueError(f"`{key}` is {value.dtype}; expected {dtype}, the policy's dtype (`.to({dtype})`).")
            if leading is None:
                leading = tuple(value.shape[:leading_dims])
                if 0 in leading:
                    raise ValueError(f"`{key}` has shape {tuple(value.shape)}: an empty batch; give at least one row.")
            elif tuple(value.shape[:leading_dims]) != leading:
                shared = "batch and time dimensions (B, T)" if leading_dims == 2 else "batch size B"
                raise ValueError(
                    f"`{key}` has leading shape {tuple(value.shape[:leading_dims])} but `{keys[0]}` has {leading}; "
                    f"every input must have the same {shared}."
                )
            if key not in self.config.image_features and not bool(torch.isfinite(value).all()):
                raise ValueError(f"`{key}` contains NaN or inf values.")
        return leading

    @staticmethod
    def _check_images(key: str, images: Tensor, leading_dims: int) -> None:
        """Camera images are channel-first floats in [0, 1] of any size (the backbone resizes them)."""
        layout = "(B, T, 3, H, W)" if leading_dims == 2 else "(B, 3, H, W)"
        if images.dim() != leading_dims + 3:
            raise ValueError(f"`{key}` has shape {tuple(images.shape)}; expected {layout}.")
        if images.shape[leading_dims] != 3:
            hint = " It looks channel-last (HWC): permute it to CHW." if images.shape[-1] == 3 else ""
            raise ValueError(f"`{key}` has shape {tuple(images.shape)}; expected {layout} with 3 channels first.{hint}")
        if not images.is_floating_point():
            raise ValueError(
                f"`{key}` is {images.dtype}; expected float images in [0, 1] (e.g. `images.float() / 255`)."
            )
        if 0 in images.shape[leading_dims + 1 :]:
            raise ValueError(f"`{key}` has shape {tuple(images.shape)}; expected {layout} with H, W >= 1.")
        if images.numel() == 0:
            return  # an empty batch, refused with the other inputs' leading shapes
        low, high = (float(v) for v in torch.aminmax(images))
        if not (math.isfinite(low) and math.isfinite(high)):
            raise ValueError(f"`{key}` contains NaN or inf values.")
        if low < 0.0 or high > 1.0:
            hint = " They look like 0-255 pixel values: divide by 255." if low >= 0.0 and 1.0 < high <= 255.0 else ""
            raise ValueError(f"`{key}` has values in [{low:g}, {high:g}]; expected float images in [0, 1].{hint}")

    def _check_noise(self, noise: Tensor, batch_size: int) -> None:
        """eps_t of eq. latent_ar2 replaces a draw of N(0, I): (B, H, A), finite, in the policy's dtype."""
        expected = (batch_size, self.config.chunk_size, self.config.action_feature.shape[0])
        dtype = self.model.tokenizer.fuse.weight.dtype
        if not isinstance(noise, Tensor) or tuple(noise.shape) != expected or noise.dtype != dtype:
            got = f"{tuple(noise.shape)} {noise.dtype}" if isinstance(noise, Tensor) else type(noise).__name__
            raise ValueError(f"`noise` is {got}; expected a {dtype} tensor of shape (B, H, A) = {expected}.")
        if not bool(torch.isfinite(noise).all()):
            raise ValueError("`noise` contains NaN or inf values.")

    # --- Checkpoints ---------------------------------------------------------------------------------------

    @classmethod
    def _load_as_safetensor(cls, model, model_file: str, map_location: str, strict: bool):
        """Load every weight or fail: LeRobot's default is strict=False, which only logs mismatches. The weights are
        read with safetensors only (no pickle): loading runs no code from the checkpoint. The one exception to
        strictness: a checkpoint without the training-draw state (``training_noise.*``, which deployment never
        reads) keeps the freshly drawn one."""
        try:
            state = load_file(model_file, device=str(map_location) if map_location else "cpu")
        except SafetensorError as error:
            raise ValueError(
                f"{model_file} is not a readable safetensors file ({error}): it is truncated or corrupted. Download it "
                "again (force_download=True for a Hub checkpoint) or save the checkpoint again."
            ) from error
        expected = model.state_dict()
        state = {**{k: v for k, v in expected.items() if k.startswith("training_noise.")}, **state}
        missing = sorted(set(expected) - set(state))
        unexpected = sorted(set(state) - set(expected))
        wrong_shape = sorted(k for k in set(expected) & set(state) if expected[k].shape != state[k].shape)
        if missing or unexpected or wrong_shape:
            raise RuntimeError(
                f"Checkpoint {Path(model_file).name} does not match its config: missing={missing[:10]} "
                f"unexpected={unexpected[:10]} wrong_shape={[(k, tuple(state[k].shape), tuple(expected[k].shape)) for k in wrong_shape[:10]]}"
            )
        model.load_state_dict(state, strict=True)
        return model

    def generate_model_card(self, dataset_repo_id, model_type, license, tags, cfg=None, dataset_meta=None):
        """The card of LeRobot's push: the plugin to install, the paper, size, data, lerobot-eval (hub_card.py)."""
        return model_card(self, dataset_repo_id, license, tags, cfg=cfg, dataset_meta=dataset_meta)

    @classmethod
    def from_pretrained(cls, pretrained_name_or_path, *, config: ChronosConfig | None = None, **kwargs):
        """As LeRobot's, but the frozen backbone is not re-downloaded (its weights are in the checkpoint), and the
        checkpoint's processor files are checked against its config first (``check_saved_processors``)."""
        hub_kwargs = {k: kwargs[k] for k in _HUB_KWARGS if k in kwargs}
        if config is None:
            config = ChronosConfig.from_pretrained(pretrained_name_or_path, **hub_kwargs)
        check_saved_processors(config, lambda name: _checkpoint_file(pretrained_name_or_path, name, hub_kwargs))
        return super().from_pretrained(pretrained_name_or_path, config=config, backbone_from_checkpoint=True, **kwargs)


def _checkpoint_file(pretrained_name_or_path, filename: str, hub_kwargs: dict) -> Path | None:
    """``filename`` of a local checkpoint folder or of a Hub repository (through the Hub cache), None if absent."""
    if Path(pretrained_name_or_path).is_dir():
        path = Path(pretrained_name_or_path) / filename
        return path if path.is_file() else None
    try:
        return Path(hf_hub_download(str(pretrained_name_or_path), filename, **hub_kwargs))
    except EntryNotFoundError:  # also LocalEntryNotFoundError: offline, and not in the cache
        return None

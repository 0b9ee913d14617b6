"""Configuration of the Chronos policy.

Defaults follow the paper (its Method section, written out in ``docs/method.md``) and, where the paper
gives no number, the public RMBench release of Chronos (token and SSM sizes, H, sigma_max, Kp, Kd, N,
the loss weights, the AR(2) latent and the optimiser). Those defaults describe a 0.3B-parameter GPU
model; the README shows the smaller settings used on a CPU.
"""

from dataclasses import dataclass, field
from importlib.metadata import version
from typing import Literal, get_args

from draccus.utils import DecodingError
from lerobot.configs import NormalizationMode, PreTrainedConfig
from lerobot.configs.types import FeatureType
from lerobot.optim import AdamWConfig, CosineDecayWithWarmupSchedulerConfig
from lerobot.utils.constants import ACTION, OBS_ENV_STATE, OBS_STATE

OBS_POINT_CLOUD = "observation.point_cloud"


@PreTrainedConfig.register_subclass("chronos")
@dataclass
class ChronosConfig(PreTrainedConfig):
    """Chronos: one state token per control step, a selective SSM over the whole episode, an IMLE
    prior over action chunks refined by a second-order bridge.

    Inputs (any combination, at least one): ``observation.state`` (proprioception p_t),
    ``observation.environment_state`` (object poses) and any other vector observation,
    ``observation.images.*`` (one or more cameras, through a frozen backbone), ``observation.point_cloud``
    of shape (N, d_r) (trainable PointNet).
    Output: ``action``.

    Args:
        max_episode_length: T, the longest episode a training sample may hold. Every training sample is
            one whole episode from its first frame: the dataset returns the window ``range(-T, T)``
            around the sampled frame and the policy keeps its un-padded span (``docs/method.md``,
            eq. trajectory_loss_sum).
        chunk_size: H, the action chunk length (eq. expert_chunk).
        n_action_steps: actions executed per generated chunk. With temporal ensembling it must be 1 and
            a chunk is generated at every control step.
        temporal_ensemble_coeff: weight exp(-coeff * i) of the i-th oldest chunk when averaging the
            chunks that cover the current step (ACT's scheme); None executes the chunk as a queue.
        token_dim: d, the size of the state token x_t and of the SSM (eq. state_token).
        proprio_dim: width of rho_prop and of each modality descriptor g_t (eq. prop_feat).
        vision_backbone: frozen image encoder E_img (eq. image_features): torchvision's ResNet18 (LeRobot ACT's
            backbone) or DINOv2 ViT-S/14 through timm (the paper's for ALOHA; extra ``[dinov2]``).
        pretrained_backbone_weights: ``"DEFAULT"`` for the backbone's pretrained weights (ImageNet for the ResNet,
            LVD-142M for DINOv2; a torchvision enum name also works for the ResNet), None for a random frozen
            initialisation. Camera images are normalised by the backbone with ImageNet statistics, not by the
            dataset's (VISUAL is IDENTITY in ``normalization_mapping``), so the feature cache and deployment agree.
            ``vision_backbone``, this and ``backbone_image_size`` are the defaults of ``lerobot-chronos-cache-features``
            too, so a cache built without backbone flags trains without them.
        backbone_image_size: (h, w) every camera image is resized to inside the policy before the backbone, in the
            feature cache and at deployment alike; multiples of 14 for DINOv2.
        standardize_image_features: standardise F_t per location and channel with the statistics of the training
            frames before the adapter (eq. feature_standardisation, our addition), computed when the policy is created
            and kept in the checkpoint (``from_pretrained`` and ``lerobot-train --resume`` load them): over every frame
            from the feature cache (``lerobot-chronos-cache-features``), or, training on the camera dataset itself,
            estimated from 500 evenly spaced frames (every frame of a smaller dataset; fewer than 100 are refused).
            The estimate decodes and encodes those frames once: about 150 s for a 50-episode, 400-frame dataset of
            the hub format (500 frames at 270-330 ms each, ResNet18 at 240x320 on a 2-core AMD EPYC beside two
            training runs; the cost does not grow with the dataset). A linear probe on a random frozen ResNet18
            places the cube 3x more precisely with them (``docs/results.md``, "Does the frozen image descriptor
            locate the cube?").
        perception_chunk_size: C, frames per no-grad backbone call (eq. chunk_token_extract).
        pointnet_dims: widths of the shared per-point MLP eta_pc (eq. point_local_feat).
        ssm_layers, ssm_state_dim, ssm_expand, ssm_conv_width, ssm_head_dim: the Mamba-2 style stack.
        ssm_scan_chunk_size: chunk length of the parallel (SSD) scan used in training.
        ssm_dt_min: lower end of the heads' initial step sizes Delta (Mamba's dt_min; Delta log-uniform in
            [ssm_dt_min, 0.1], the decay |A| uniform in [1, 16]), so the slowest initial time constant
            1 / (Delta |A|) is 1 / ssm_dt_min steps. At Mamba's 1e-3 about 1.6% of the heads start with a time
            constant over 300 steps (an expected 0.26 of the CPU preset's 16), at 1e-4 about 22%
            (``docs/results.md``, "How long the SSM remembers at initialisation").
        markovian: ablation, the Markovian policy of eq. markov_policy: the SSM starts from the zero state at
            every step, so y_t depends on x_t alone; the network, losses and deployment are otherwise
            unchanged. It measures what history buys on a task (``docs/results.md``).
        history_window_frames: k, the window baseline of eq. window_policy; None (the default) is the full history.
            At step t the SSM starts from the zero state and reads only the tokens of the k frames
            t - (k-1)s, ..., t - s, t, and y_t is its output at t; the tokenizer, the head, the losses and
            deployment are otherwise unchanged. The paper's o_{t-K:t} is s = 1, k = K + 1; the stride is LeRobot's
            pi05 MEM option's, whose k = 6 frames one second apart are ``history_window_frames=6`` with the default
            stride at ALOHA's 50 fps. A frame before the episode start is skipped, not fed as a token: the SSM's
            state before the earliest frame that exists is the zero state, as before step 0 of the full history (a
            zero token is not nothing: the blocks' LayerNorm and conv biases turn it into an input that moves the
            state). So a step t < (k-1)s reads t // s + 1 frames, and y_0 is the full history's y_0.
        history_window_stride: s, the steps between two frames of the window (50: one second at 50 fps); the window
            spans (k-1)s + 1 steps (``history_window_span``), at most ``max_episode_length``.
        condition_dim: size of c_t = Gamma(y_t, x_t) (eq. condition_mlp).
        imle_samples: K candidates per condition (eq. imle_samples). K trades mode coverage for memory: with
            K at least the number of modes at an aliased moment, a generator that ignores y_t meets the
            nearest-sample objective nearly as well as one that uses it. Try 1 when a remembered choice
            stays at chance and the demonstrations are unimodal given the history (measurements in
            ``docs/results.md``).
        imle_distance: d(., .) of eq. imle_nearest, mean over the chunk in normalised action space.
            Also the loss of the regression ablation (``action_generator="regression"``).
        generator_dim, generator_blocks: width and depth of the FiLM residual MLP generator G (eq. imle_samples),
            and of the denoiser of the diffusion and flow-matching heads.
        action_generator: what maps c_t to an action chunk. ``"imle"``: the paper's implicit generator G(z_t, c_t)
            trained by nearest-sample matching (eq. imle_objective_nearest). Ablations: ``"regression"``, the same
            network fed the zero latent and trained by the mean of d(., .) (a deterministic regression head);
            ``"diffusion"``, a denoising-diffusion head on the chunk conditioned on c_t (DDIM, epsilon prediction,
            diffusers' scheduler; extra ``[ablations]``); ``"flow_matching"``, a flow-matching head on the chunk
            conditioned on c_t (diffusers' Euler scheduler; extra ``[ablations]``).
        use_bridge: refine the generated chunk q_0 with the second-order bridge (eq. symplectic_euler); False
            executes q_0 itself ("w/o SB"). The diffusion and flow-matching heads need False.
        bridge_hidden_dim: width of the acceleration field f_psi.
        bridge_sigma_max: sigma_max, the peak of the bridge's noise schedule (eq. quartic_sigma).
        bridge_noise_schedule: sigma(s) of the noisy bridge states in training (eq. noisy_bridge): ``"quartic"``, the
            paper's (eq. quartic_sigma), or ``"first_order"``, the paper's "first-order schedule" ablation
            (eq. first_order_sigma), which breaks the velocity half of eq. noise_boundary.
        bridge_kp, bridge_kd: Kp, Kd of the target acceleration (eq. target_acc).
        bridge_steps: N integration steps at inference (eq. symplectic_euler); can be changed at evaluation
            (``lerobot-eval --policy.path=... --policy.bridge_steps=3``), as in the paper's step table.
        bridge_time_grid: where in each integration step the field is evaluated (eq. symplectic_euler):
            ``"exact_landing"``, s_r = (r + c_N) / N (ours, lands on q_1 for the spline field), or ``"left"``,
            s_r = r / N (the reference code's). Used by L_BC in training and at inference.
        denoising_steps: sampling steps of the diffusion and flow-matching heads at inference (LeRobot's
            ``num_inference_steps``); can be changed at evaluation like ``bridge_steps``.
        diffusion_train_timesteps: K_train, the discrete timesteps of the diffusion head's forward process
            (LeRobot's ``num_train_timesteps``).
        acc_loss_weight, bc_loss_weight: lambda_acc, lambda_bc of eq. total_loss.
        head_loss_steps: m, the number of valid steps per episode at which the action head's losses (L_IMLE, L_acc,
            L_BC, or an ablation head's loss) are taken at each optimizer step; None (the default) takes them at every
            valid step, the paper's eq. trajectory_loss_sum. The tokenizer and the SSM still run over the whole
            episode, and each taken step back-propagates through the whole history before it. The m steps are drawn
            uniformly without replacement from the keyed training draws (training_noise.py), and each taken step
            of an episode with L valid steps weighs L / m: the loss is an unbiased estimate of the every-step loss at
            about m / L of the head's cost. An episode with at most m valid steps takes them all.
        latent_alpha, latent_theta: alpha, theta of the AR(2) latent (eq. latent_ar2). The latent z_t feeds the
            IMLE generator, or is the initial noise of the diffusion and flow-matching heads; the regression
            head draws none.

    The paper's ALOHA insertion ablation (50 demonstrations, 50 trials; ``docs/method.md``, "Ablations") as
    combinations of these fields, every row with the same tokenizer, SSM and c_t:

        paper row (action head, success)              action_generator  use_bridge  bridge_noise_schedule
        Chronos (IMLE prior + SB, quartic, 90%)        imle              true        quartic
        w/o IMLE/SB (regression, 76%)                  regression        false       -
        w/ diffusion (66%)                             diffusion         false       -
        w/ flow (flow matching, 72%)                   flow_matching     false       -
        w/o SB (IMLE, 86%)                             imle              false       -
        w/o IMLE (regression prior + SB, 84%)          regression        true        quartic
        w/ first-order schedule (72%)                  imle              true        first_order

    The paper's step table (N = 1..15) is one trained checkpoint evaluated at several ``bridge_steps``;
    ``bridge_time_grid="left"`` is the reference code's integrator beside ours.
    """

    # Episodes and action chunks.
    max_episode_length: int = 500
    chunk_size: int = 16
    n_action_steps: int = 1
    temporal_ensemble_coeff: float | None = 0.01

    normalization_mapping: dict[str, NormalizationMode] = field(
        default_factory=lambda: {
            "VISUAL": NormalizationMode.IDENTITY,
            "STATE": NormalizationMode.MEAN_STD,
            "ENV": NormalizationMode.MEAN_STD,
            "ACTION": NormalizationMode.MEAN_STD,
        }
    )

    # State tokens.
    token_dim: int = 1024
    proprio_dim: int = 512
    vision_backbone: Literal["resnet18", "dinov2_vits14"] = "resnet18"
    pretrained_backbone_weights: str | None = "DEFAULT"
    backbone_image_size: tuple[int, int] = (240, 320)
    standardize_image_features: bool = True
    perception_chunk_size: int = 64
    pointnet_dims: tuple[int, ...] = (64, 128, 256, 512)

    # Selective SSM.
    ssm_layers: int = 6
    ssm_state_dim: int = 256
    ssm_expand: int = 2
    ssm_conv_width: int = 4
    ssm_head_dim: int = 64
    ssm_scan_chunk_size: int = 64
    ssm_dt_min: float = 1e-3
    markovian: bool = False
    history_window_frames: int | None = None
    history_window_stride: int = 50

    # Condition and IMLE prior.
    condition_dim: int = 1024
    imle_samples: int = 5
    imle_distance: Literal["l1", "l2"] = "l2"
    generator_dim: int = 512
    generator_blocks: int = 4
    action_generator: Literal["imle", "regression", "diffusion", "flow_matching"] = "imle"
    use_bridge: bool = True

    # Second-order bridge.
    bridge_hidden_dim: int = 512
    bridge_sigma_max: float = 0.03
    bridge_noise_schedule: Literal["quartic", "first_order"] = "quartic"
    bridge_kp: float = 4.0
    bridge_kd: float = 4.0
    bridge_steps: int = 5
    bridge_time_grid: Literal["exact_landing", "left"] = "exact_landing"

    # Diffusion and flow-matching heads (ablations).
    denoising_steps: int = 10
    diffusion_train_timesteps: int = 100

    # Loss.
    acc_loss_weight: float = 0.1
    bc_loss_weight: float = 1.0
    head_loss_steps: int | None = None

    # Temporally correlated latent at inference.
    latent_alpha: float = 0.9
    latent_theta: float = 0.1

    # Optimiser and schedule presets.
    optimizer_lr: float = 1.7e-4
    optimizer_weight_decay: float = 1e-4
    optimizer_grad_clip_norm: float = 1.0
    scheduler_warmup_steps: int = 1000
    scheduler_decay_steps: int = 100_000
    scheduler_decay_lr: float = 1.7e-6

    def __post_init__(self):
        super().__post_init__()
        positive_ints = {
            "max_episode_length": self.max_episode_length,
            "chunk_size": self.chunk_size,
            "n_action_steps": self.n_action_steps,
            "token_dim": self.token_dim,
            "proprio_dim": self.proprio_dim,
            "perception_chunk_size": self.perception_chunk_size,
            "ssm_layers": self.ssm_layers,
            "ssm_state_dim": self.ssm_state_dim,
            "ssm_expand": self.ssm_expand,
            "ssm_conv_width": self.ssm_conv_width,
            "ssm_head_dim": self.ssm_head_dim,
            "ssm_scan_chunk_size": self.ssm_scan_chunk_size,
            "condition_dim": self.condition_dim,
            "imle_samples": self.imle_samples,
            "generator_dim": self.generator_dim,
            "generator_blocks": self.generator_blocks,
            "bridge_hidden_dim": self.bridge_hidden_dim,
            "bridge_steps": self.bridge_steps,
            "denoising_steps": self.denoising_steps,
            "diffusion_train_timesteps": self.diffusion_train_timesteps,
            "history_window_stride": self.history_window_stride,
        }
        for name, value in positive_ints.items():
            if not isinstance(value, int) or value < 1:
                raise ValueError(f"`{name}` must be a positive integer, got {value!r}.")
        if self.n_action_steps > self.chunk_size:
            raise ValueError(
                f"`n_action_steps` ({self.n_action_steps}) cannot exceed `chunk_size` ({self.chunk_size})."
            )
        if self.temporal_ensemble_coeff is not None and self.n_action_steps != 1:
            raise ValueError(
                "Temporal ensembling regenerates the chunk at every control step, so `n_action_steps` must "
                f"be 1; got n_action_steps={self.n_action_steps}. Set temporal_ensemble_coeff=None to "
                "execute chunks as a queue."
            )
        if (self.ssm_expand * self.token_dim) % self.ssm_head_dim != 0:
            raise ValueError(
                f"ssm_expand * token_dim ({self.ssm_expand * self.token_dim}) must be divisible by "
                f"ssm_head_dim ({self.ssm_head_dim})."
            )
        if len(self.backbone_image_size) != 2 or any(not isinstance(d, int) or d < 1 for d in self.backbone_image_size):
            raise ValueError(
                f"`backbone_image_size` must be two positive ints (h, w), got {self.backbone_image_size!r}."
            )
        if self.vision_backbone == "dinov2_vits14":
            if any(d % 14 for d in self.backbone_image_size):
                raise ValueError(
                    f"DINOv2 ViT-S/14 needs `backbone_image_size` in multiples of 14, got {self.backbone_image_size!r} "
                    "(e.g. --policy.backbone_image_size='[224,294]')."
                )
            if self.pretrained_backbone_weights not in (None, "DEFAULT"):
                raise ValueError(
                    "`pretrained_backbone_weights` of dinov2_vits14 is 'DEFAULT' (timm's LVD-142M weights) or null, "
                    f"got {self.pretrained_backbone_weights!r}."
                )
        if not self.pointnet_dims or any(d < 1 for d in self.pointnet_dims):
            raise ValueError(f"`pointnet_dims` must be positive widths, got {self.pointnet_dims!r}.")
        if not 0.0 <= self.bridge_sigma_max <= 1.0:
            raise ValueError(f"`bridge_sigma_max` must lie in [0, 1] (normalised units), got {self.bridge_sigma_max}.")
        for name, value in {"bridge_kp": self.bridge_kp, "bridge_kd": self.bridge_kd}.items():
            if not 0.0 <= value <= 100.0:
                raise ValueError(f"`{name}` must lie in [0, 100], got {value}.")
        if not 0.0 <= self.latent_alpha < 1.0:
            raise ValueError(f"`latent_alpha` must lie in [0, 1), got {self.latent_alpha}.")
        if not 0.0 < self.latent_theta <= 3.14159265 / 2:
            raise ValueError(f"`latent_theta` must lie in (0, pi/2], got {self.latent_theta}.")
        if self.acc_loss_weight < 0 or self.bc_loss_weight < 0:
            raise ValueError(
                f"Loss weights must be non-negative, got acc={self.acc_loss_weight}, bc={self.bc_loss_weight}."
            )
        if self.head_loss_steps is not None and (not isinstance(self.head_loss_steps, int) or self.head_loss_steps < 1):
            raise ValueError(
                f"`head_loss_steps` is the number of valid steps per episode whose head losses are taken, a positive "
                f"integer, or null for every step; got {self.head_loss_steps!r}."
            )
        if not 0.0 < self.ssm_dt_min < 0.1:
            raise ValueError(
                f"`ssm_dt_min` is the smallest initial step size Delta of the SSM's heads, in (0, 0.1) (0.1 is the "
                f"largest); got {self.ssm_dt_min!r}."
            )
        self._check_history_window()
        self._check_action_generation()

    def _check_history_window(self) -> None:
        """The window of eq. window_policy: k >= 1 frames inside one episode window, and not with ``markovian``."""
        k, s = self.history_window_frames, self.history_window_stride
        if k is None:
            if s != 50:
                raise ValueError(
                    f"history_window_stride={s} does nothing without a window: set history_window_frames (k) too, "
                    "or leave history_window_stride at 50."
                )
            return
        if not isinstance(k, int) or k < 1:
            raise ValueError(
                f"`history_window_frames` is the number k of frames the window policy reads (eq. window_policy), a "
                f"positive integer, or null for the full history; got {k!r}."
            )
        if self.history_window_span > self.max_episode_length:
            raise ValueError(
                f"history_window_frames={k} at history_window_stride={s} spans (k-1)*s + 1 = "
                f"{self.history_window_span} steps, longer than max_episode_length={self.max_episode_length}: fewer "
                "frames, a shorter stride, or a longer max_episode_length."
            )
        if self.markovian:
            raise ValueError(
                f"markovian=true (eq. markov_policy) and history_window_frames={k} (eq. window_policy) are two "
                "different baselines: set one of them (history_window_frames=1 is the Markovian policy too)."
            )

    def _check_action_generation(self) -> None:
        """The ablation fields take one of their values, and only in combinations that mean something."""
        choices = {
            "action_generator": self.action_generator,
            "bridge_noise_schedule": self.bridge_noise_schedule,
            "bridge_time_grid": self.bridge_time_grid,
        }
        for name, value in choices.items():
            allowed = get_args(self.__dataclass_fields__[name].type)
            if value not in allowed:
                raise ValueError(f"`{name}` must be one of {list(allowed)}, got {value!r}.")
        if self.denoises and self.use_bridge:
            raise ValueError(
                f"action_generator={self.action_generator!r} generates the chunk itself, and the bridge refines an "
                "IMLE or regression prior only; add --policy.use_bridge=false (the paper's "
                f"\"Chronos w/ {'diffusion' if self.action_generator == 'diffusion' else 'flow'}\")."
            )
        if not self.use_bridge:
            for name, value, default in (
                ("bridge_noise_schedule", self.bridge_noise_schedule, "quartic"),
                ("bridge_time_grid", self.bridge_time_grid, "exact_landing"),
            ):
                if value != default:
                    raise ValueError(
                        f"{name}={value!r} does nothing with use_bridge=false; leave it at {default!r} or set "
                        "use_bridge=true."
                    )
        if self.action_generator == "diffusion" and self.denoising_steps > self.diffusion_train_timesteps:
            raise ValueError(
                f"`denoising_steps` ({self.denoising_steps}) cannot exceed `diffusion_train_timesteps` "
                f"({self.diffusion_train_timesteps}): DDIM samples a subset of the training timesteps."
            )

    @property
    def denoises(self) -> bool:
        """True for the diffusion and flow-matching heads, which generate the chunk from noise by iterated denoising."""
        return self.action_generator in ("diffusion", "flow_matching")

    @property
    def history_window_span(self) -> int | None:
        """(k-1)s + 1, the steps from the window's oldest frame to the present (eq. window_policy); None for the full
        history."""
        k = self.history_window_frames
        return None if k is None else (k - 1) * self.history_window_stride + 1

    @property
    def draws_latent(self) -> bool:
        """Whether deployment draws the AR(2) latent z_t (eq. latent_ar2): every generator except regression."""
        return self.action_generator != "regression"

    @classmethod
    def from_pretrained(cls, pretrained_name_or_path, **kwargs) -> "ChronosConfig":
        """As LeRobot's, with errors that name the file: a config.json this version cannot read (draccus names the
        field it does not know or cannot parse), or the config of another policy type.

        config.json records no plugin version: draccus refuses a field this version does not know (one added by
        a later version), and a field it lacks (a checkpoint older than the field) takes its default.
        """
        try:
            config = super().from_pretrained(pretrained_name_or_path, **kwargs)
        except DecodingError as error:
            raise ValueError(
                f"config.json of {pretrained_name_or_path} does not fit ChronosConfig of lerobot_policy_chronos "
                f"{version('lerobot_policy_chronos')}: {error}. A field this version does not know comes from another "
                "version of the plugin: install the version that wrote the checkpoint."
            ) from error
        if not isinstance(config, cls):
            raise ValueError(
                f"config.json of {pretrained_name_or_path} is a `{config.type}` policy, not `chronos`; load it with "
                f"that policy's class (or --policy.path, which picks it)."
            )
        return config

    # --- Features -----------------------------------------------------------------------------------

    @property
    def point_cloud_feature(self):
        return self.input_features.get(OBS_POINT_CLOUD) if self.input_features else None

    @property
    def vector_features(self):
        """Every 1-d observation: proprioception, environment state, and any other vector the dataset has."""
        return {
            k: f
            for k, f in (self.input_features or {}).items()
            if f.type in (FeatureType.STATE, FeatureType.ENV) and k != OBS_POINT_CLOUD
        }

    def validate_features(self) -> None:
        names = list(self.input_features or {})
        if not (self.vector_features or self.image_features or self.point_cloud_feature):
            raise ValueError(
                f"Chronos needs at least one of `{OBS_STATE}`, `{OBS_ENV_STATE}`, `observation.images.*` or "
                f"`{OBS_POINT_CLOUD}` among its input features; got {names}."
            )
        if self.action_feature is None:
            raise ValueError(f"Chronos needs an `{ACTION}` output feature; got {list(self.output_features or {})}.")
        if len(self.action_feature.shape) != 1:
            raise ValueError(f"`{ACTION}` must be a vector, got shape {self.action_feature.shape}.")
        for key, feature in self.image_features.items():
            if len(feature.shape) != 3 or feature.shape[0] != 3:
                raise ValueError(f"Image feature `{key}` must have shape (C, H, W) with C = 3, got {feature.shape}.")
        pc = self.point_cloud_feature
        if pc is not None and len(pc.shape) != 2:
            raise ValueError(f"`{OBS_POINT_CLOUD}` must have shape (num_points, point_dim), got {pc.shape}.")
        for key, feature in (self.input_features or {}).items():
            if feature.type not in (FeatureType.STATE, FeatureType.ENV, FeatureType.VISUAL):
                raise ValueError(f"Chronos cannot tokenize `{key}` of type {feature.type.value}.")
            if feature.type is not FeatureType.VISUAL and key != OBS_POINT_CLOUD and len(feature.shape) != 1:
                raise ValueError(f"`{key}` must be a vector, got shape {feature.shape}.")

    # --- Data windows: one whole episode per sample -------------------------------------------------

    @property
    def episode_window(self) -> list[int]:
        """Frame offsets requested around the sampled frame: range(-T, T) always contains a whole
        episode of length <= T with at least one pad before its first frame."""
        return list(range(-self.max_episode_length, self.max_episode_length))

    @property
    def observation_delta_indices(self) -> list[int]:
        return self.episode_window

    @property
    def action_delta_indices(self) -> list[int]:
        return self.episode_window

    @property
    def reward_delta_indices(self) -> None:
        return None

    # --- Optimisation presets -----------------------------------------------------------------------

    def get_optimizer_preset(self) -> AdamWConfig:
        return AdamWConfig(
            lr=self.optimizer_lr,
            weight_decay=self.optimizer_weight_decay,
            grad_clip_norm=self.optimizer_grad_clip_norm,
        )

    def get_scheduler_preset(self) -> CosineDecayWithWarmupSchedulerConfig:
        return CosineDecayWithWarmupSchedulerConfig(
            num_warmup_steps=self.scheduler_warmup_steps,
            num_decay_steps=self.scheduler_decay_steps,
            peak_lr=self.optimizer_lr,
            decay_lr=self.scheduler_decay_lr,
        )

"""ChronosConfig: paper defaults, range checks with clear messages, feature validation, presets."""

import pytest
from lerobot.configs.types import FeatureType, NormalizationMode, PolicyFeature
from lerobot.optim import AdamWConfig, CosineDecayWithWarmupSchedulerConfig

from lerobot_chronos.configuration_chronos import OBS_POINT_CLOUD, ChronosConfig
from lerobot_chronos.presets import ALOHA_ABLATIONS

ACTION = {"action": PolicyFeature(type=FeatureType.ACTION, shape=(14,))}


def test_paper_defaults():
    cfg = ChronosConfig()
    assert (cfg.chunk_size, cfg.imle_samples, cfg.bridge_steps) == (16, 5, 5)
    assert (cfg.bridge_sigma_max, cfg.bridge_kp, cfg.bridge_kd) == (0.03, 4.0, 4.0)
    assert (cfg.acc_loss_weight, cfg.bc_loss_weight) == (0.1, 1.0)
    assert (cfg.latent_alpha, cfg.latent_theta) == (0.9, 0.1)
    assert (cfg.token_dim, cfg.ssm_layers, cfg.ssm_state_dim, cfg.ssm_expand, cfg.ssm_conv_width) == (1024, 6, 256, 2, 4)
    assert cfg.optimizer_lr == 1.7e-4 and cfg.optimizer_weight_decay == 1e-4 and cfg.optimizer_grad_clip_norm == 1.0


@pytest.mark.parametrize(
    ("overrides", "message"),
    [
        ({"chunk_size": 0}, "`chunk_size` must be a positive integer, got 0"),
        ({"imle_samples": 0}, "`imle_samples` must be a positive integer"),
        ({"bridge_steps": -1}, "`bridge_steps` must be a positive integer, got -1"),
        ({"token_dim": 0}, "`token_dim` must be a positive integer"),
        ({"n_action_steps": 20, "temporal_ensemble_coeff": None}, "cannot exceed `chunk_size`"),
        ({"n_action_steps": 4}, "`n_action_steps` must\nbe 1|n_action_steps=4"),
        ({"bridge_sigma_max": -0.1}, "`bridge_sigma_max` must lie in \\[0, 1\\]"),
        ({"bridge_kp": -1.0}, "`bridge_kp` must lie in \\[0, 100\\]"),
        ({"bridge_kd": 1e4}, "`bridge_kd` must lie in \\[0, 100\\]"),
        ({"latent_alpha": 1.0}, "`latent_alpha` must lie in \\[0, 1\\)"),
        ({"latent_theta": 0.0}, "`latent_theta` must lie in \\(0, pi/2\\]"),
        ({"ssm_head_dim": 48}, "must be divisible by\nssm_head_dim|divisible by ssm_head_dim \\(48\\)"),
        ({"pointnet_dims": ()}, "`pointnet_dims` must be positive widths"),
        ({"acc_loss_weight": -1.0}, "Loss weights must be non-negative"),
        ({"backbone_image_size": (240,)}, "`backbone_image_size` must be two positive ints"),
        ({"backbone_image_size": (0, 320)}, "`backbone_image_size` must be two positive ints"),
        ({"vision_backbone": "dinov2_vits14"}, "multiples of 14, got \\(240, 320\\)"),
        (
            {"vision_backbone": "dinov2_vits14", "backbone_image_size": (224, 294),
             "pretrained_backbone_weights": "ResNet18_Weights.IMAGENET1K_V1"},
            "dinov2_vits14 is 'DEFAULT'",
        ),
        ({"action_generator": "vae"}, "`action_generator` must be one of \\['imle', 'regression', 'diffusion', 'flow_matching'\\], got 'vae'"),
        ({"bridge_noise_schedule": "linear"}, "`bridge_noise_schedule` must be one of \\['quartic', 'first_order'\\]"),
        ({"bridge_time_grid": "mid"}, "`bridge_time_grid` must be one of \\['exact_landing', 'left'\\], got 'mid'"),
        ({"action_generator": "diffusion"}, "action_generator='diffusion' generates the chunk itself.*use_bridge=false"),
        ({"action_generator": "flow_matching"}, "use_bridge=false \\(the paper's \"Chronos w/ flow\"\\)"),
        ({"use_bridge": False, "bridge_noise_schedule": "first_order"}, "bridge_noise_schedule='first_order' does nothing"),
        ({"use_bridge": False, "bridge_time_grid": "left"}, "bridge_time_grid='left' does nothing with use_bridge=false"),
        ({"denoising_steps": 0}, "`denoising_steps` must be a positive integer, got 0"),
        ({"head_loss_steps": 0}, "`head_loss_steps` is the number of valid steps .* got 0"),
        ({"head_loss_steps": -8}, "`head_loss_steps` .* a positive integer, or null for every step; got -8"),
        ({"head_loss_steps": 0.125}, "`head_loss_steps` .* got 0.125"),
        ({"ssm_dt_min": 0.0}, "`ssm_dt_min` is the smallest initial step size .* in \\(0, 0.1\\) .* got 0.0"),
        ({"ssm_dt_min": 0.5}, "`ssm_dt_min` .* got 0.5"),
        ({"history_window_frames": 0}, "`history_window_frames` is the number k of frames .* got 0"),
        ({"history_window_frames": -2}, "positive integer, or null for the full history; got -2"),
        ({"history_window_frames": 3, "history_window_stride": 0}, "`history_window_stride` must be a positive integer, got 0"),
        ({"history_window_stride": 30}, "history_window_stride=30 does nothing without a window: set history_window_frames"),
        (
            {"history_window_frames": 6, "max_episode_length": 250},
            "history_window_frames=6 at history_window_stride=50 spans \\(k-1\\)\\*s \\+ 1 = 251 steps, longer than "
            "max_episode_length=250",
        ),
        ({"history_window_frames": 6, "markovian": True}, "markovian=true .* and history_window_frames=6 .* set one of them"),
        (
            {"action_generator": "diffusion", "use_bridge": False, "denoising_steps": 200},
            "`denoising_steps` \\(200\\) cannot exceed `diffusion_train_timesteps` \\(100\\)",
        ),
    ],
)
def test_out_of_range_hyperparameters_are_refused(overrides, message):
    with pytest.raises(ValueError, match=message):
        ChronosConfig(**overrides)


def test_a_window_may_span_the_whole_episode_window():
    """(k-1)s + 1 = max_episode_length is allowed: LeRobot MEM's 6 frames at 50 fps span 251 steps."""
    assert ChronosConfig(history_window_frames=6, max_episode_length=251).history_window_span == 251
    assert ChronosConfig(history_window_frames=1, history_window_stride=7, max_episode_length=1).history_window_span == 1


def test_every_ablation_of_the_papers_table_is_a_valid_config():
    paper = ChronosConfig()
    assert (paper.action_generator, paper.use_bridge, paper.bridge_noise_schedule, paper.bridge_time_grid) == (
        "imle", True, "quartic", "exact_landing"
    )
    for overrides in ALOHA_ABLATIONS.values():
        config = ChronosConfig(**overrides)
        assert config.denoises == (config.action_generator in ("diffusion", "flow_matching"))
        assert config.draws_latent == (config.action_generator != "regression")


def test_no_observation_feature_names_what_is_missing():
    cfg = ChronosConfig(input_features={}, output_features=ACTION)
    with pytest.raises(ValueError, match="observation.state.*observation.environment_state.*observation.images"):
        cfg.validate_features()


def test_missing_action_feature():
    cfg = ChronosConfig(input_features={"observation.state": PolicyFeature(FeatureType.STATE, (14,))})
    with pytest.raises(ValueError, match="needs an `action` output feature"):
        cfg.validate_features()


@pytest.mark.parametrize(
    ("features", "message"),
    [
        ({"observation.images.top": PolicyFeature(FeatureType.VISUAL, (480, 640))}, "must have shape \\(C, H, W\\)"),
        ({OBS_POINT_CLOUD: PolicyFeature(FeatureType.STATE, (1024,))}, "num_points, point_dim"),
        ({"observation.state": PolicyFeature(FeatureType.STATE, (2, 7))}, "`observation.state` must be a vector"),
        (
            {
                "observation.state": PolicyFeature(FeatureType.STATE, (14,)),
                "observation.language": PolicyFeature(FeatureType.LANGUAGE, (1,)),
            },
            "cannot tokenize `observation.language`",
        ),
    ],
)
def test_bad_feature_shapes_and_unknown_features(features, message):
    cfg = ChronosConfig(input_features=features, output_features=ACTION)
    with pytest.raises(ValueError, match=message):
        cfg.validate_features()


def test_every_supported_feature_combination_validates():
    cfg = ChronosConfig(
        input_features={
            "observation.state": PolicyFeature(FeatureType.STATE, (14,)),
            "observation.environment_state": PolicyFeature(FeatureType.ENV, (7,)),
            "observation.images.top": PolicyFeature(FeatureType.VISUAL, (3, 480, 640)),
            "observation.images.wrist": PolicyFeature(FeatureType.VISUAL, (3, 480, 640)),
            OBS_POINT_CLOUD: PolicyFeature(FeatureType.STATE, (1024, 6)),
            "observation.effort": PolicyFeature(FeatureType.STATE, (14,)),
        },
        output_features=ACTION,
    )
    cfg.validate_features()
    assert set(cfg.vector_features) == {"observation.state", "observation.environment_state", "observation.effort"}
    used_types = {f.type.value for f in {**cfg.input_features, **cfg.output_features}.values()}
    assert used_types <= set(cfg.normalization_mapping)
    assert cfg.normalization_mapping["ENV"] is NormalizationMode.MEAN_STD


def test_whole_episode_windows_and_presets():
    cfg = ChronosConfig(max_episode_length=7)
    assert cfg.observation_delta_indices == list(range(-7, 7)) == cfg.action_delta_indices
    assert cfg.reward_delta_indices is None
    optimizer = cfg.get_optimizer_preset()
    assert isinstance(optimizer, AdamWConfig) and optimizer.lr == 1.7e-4 and optimizer.grad_clip_norm == 1.0
    scheduler = cfg.get_scheduler_preset()
    assert isinstance(scheduler, CosineDecayWithWarmupSchedulerConfig) and scheduler.peak_lr == cfg.optimizer_lr

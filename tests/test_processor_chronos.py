"""Chronos pre/post-processing: every feature type normalised, point clouds left in metric units."""

import torch
from lerobot.configs.types import FeatureType, PolicyFeature
from lerobot.policies.factory import make_pre_post_processors

from lerobot_chronos.configuration_chronos import OBS_POINT_CLOUD, ChronosConfig
from lerobot_chronos.processor_chronos import make_chronos_pre_post_processors

FEATURES = {
    "observation.state": PolicyFeature(FeatureType.STATE, (2,)),
    "observation.environment_state": PolicyFeature(FeatureType.ENV, (2,)),
    OBS_POINT_CLOUD: PolicyFeature(FeatureType.STATE, (4, 3)),
}
STATS = {
    "observation.state": {"mean": torch.tensor([1.0, 2.0]), "std": torch.tensor([2.0, 4.0])},
    "observation.environment_state": {"mean": torch.tensor([-1.0, 0.0]), "std": torch.tensor([0.5, 0.5])},
    OBS_POINT_CLOUD: {"mean": torch.full((4, 3), 100.0), "std": torch.full((4, 3), 100.0)},
    "action": {"mean": torch.tensor([0.0, 10.0]), "std": torch.tensor([1.0, 5.0])},
}


def make():
    cfg = ChronosConfig(
        input_features=FEATURES,
        output_features={"action": PolicyFeature(FeatureType.ACTION, (2,))},
        device="cpu",
        pretrained_backbone_weights=None,
    )
    return cfg, *make_chronos_pre_post_processors(cfg, STATS)


def test_normalises_state_env_and_action_but_not_point_clouds():
    _, pre, post = make()
    points = torch.randn(1, 4, 3)
    out = pre(
        {
            "observation.state": torch.tensor([3.0, 6.0]),  # unbatched: the pipeline adds the batch dimension
            "observation.environment_state": torch.tensor([0.0, 1.0]),
            OBS_POINT_CLOUD: points,
        }
    )
    torch.testing.assert_close(out["observation.state"], torch.tensor([[1.0, 1.0]]))  # (x - mean) / std
    torch.testing.assert_close(out["observation.environment_state"], torch.tensor([[2.0, 2.0]]))
    torch.testing.assert_close(out[OBS_POINT_CLOUD], points, rtol=0, atol=0)
    torch.testing.assert_close(post(torch.tensor([[1.0, 1.0]])), torch.tensor([[1.0, 15.0]]))


def test_pipelines_round_trip_through_save_and_load(tmp_path):
    cfg, pre, post = make()
    pre.save_pretrained(tmp_path)
    post.save_pretrained(tmp_path)
    pre2, post2 = make_pre_post_processors(cfg, pretrained_path=str(tmp_path))
    obs = {
        "observation.state": torch.randn(1, 2),
        "observation.environment_state": torch.randn(1, 2),
        OBS_POINT_CLOUD: torch.randn(1, 4, 3),
    }
    for key, value in pre(obs).items():
        if isinstance(value, torch.Tensor):
            torch.testing.assert_close(pre2(obs)[key], value, rtol=0, atol=0)
    action = torch.randn(1, 2)
    torch.testing.assert_close(post2(action), post(action), rtol=0, atol=0)


def test_a_feature_that_barely_moves_is_not_amplified_and_actions_round_trip():
    # LeRobot's aggregated statistics of an idle arm's joint, as a put_back recording has them: the joint sits at
    # 1.16 with a jitter of 3e-4, yet its std comes out as 0 and its mean 3.1e-6 off. Divided by LeRobot's
    # epsilon of 1e-8 the state would reach 3e4 and the action target 310.
    stats = {
        "observation.state": {"mean": torch.tensor([1.1600031, 0.0]), "std": torch.tensor([0.0, 0.2])},
        "observation.environment_state": STATS["observation.environment_state"],
        "action": {"mean": torch.tensor([1.1600031, 0.0]), "std": torch.tensor([0.0, 0.2])},
    }
    cfg = ChronosConfig(
        input_features={k: FEATURES[k] for k in ("observation.state", "observation.environment_state")},
        output_features={"action": PolicyFeature(FeatureType.ACTION, (2,))},
        device="cpu",
        pretrained_backbone_weights=None,
    )
    pre, post = make_chronos_pre_post_processors(cfg, stats)
    jittered = torch.tensor([1.1603, 0.1])
    out = pre({"observation.state": jittered, "observation.environment_state": torch.zeros(2)})
    assert out["observation.state"].abs().max() < 1.0  # (1.1603 - 1.1600031) / 1e-3 = 0.3; x / 0.2 = 0.5
    torch.testing.assert_close(out["observation.state"], torch.tensor([[0.2969, 0.5]]), atol=1e-3, rtol=0)
    action = torch.tensor([[1.16, 0.3]])
    normalised = (action - stats["action"]["mean"]) / torch.tensor([1e-3, 0.2])
    assert normalised.abs().max() < 2.0
    torch.testing.assert_close(post(normalised), action, atol=1e-6, rtol=0)  # unnormalising inverts it exactly
    torch.testing.assert_close(stats["action"]["std"], torch.tensor([0.0, 0.2]))  # the caller's stats untouched

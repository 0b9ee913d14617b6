"""State tokens (eq. state_token, pc_token, image_token, chunk_token_extract)."""

import pytest
import torch

from lerobot_chronos.modeling_chronos import ChronosPolicy
from lerobot_chronos.tokens import (
    FrozenImageEncoder,
    ImageAdapter,
    PointNetEncoder,
    StateTokenizer,
    backbone_feature_shape,
)
from tests.helpers import config_for, episode_dataset, first_frames_batch


def make_tokenizer(chunk: int = 3) -> StateTokenizer:
    return StateTokenizer(
        vector_dims={"observation.state": 4, "observation.environment_state": 2},
        image_keys=["observation.images.top", "observation.images.wrist"],
        backbone="resnet18",
        point_cloud_key="observation.point_cloud",
        point_cloud_shape=(20, 6),
        token_dim=24,
        descriptor_dim=16,
        backbone_weights=None,
        backbone_image_size=(40, 48),
        perception_chunk_size=chunk,
        pointnet_widths=(8, 16),
    )


def observations(b: int = 2, l: int = 5) -> dict[str, torch.Tensor]:
    return {
        "observation.state": torch.randn(b, l, 4),
        "observation.environment_state": torch.randn(b, l, 2),
        "observation.images.top": torch.randn(b, l, 3, 40, 48),
        "observation.images.wrist": torch.randn(b, l, 3, 40, 48),
        "observation.point_cloud": torch.randn(b, l, 20, 6),
    }


def test_one_token_per_step_from_every_modality():
    tokenizer = make_tokenizer()
    obs = observations()
    x = tokenizer(obs)
    assert x.shape == (2, 5, 24)
    # LayerNorm at the end of eq. image_token: zero mean, unit variance per token.
    torch.testing.assert_close(x.mean(-1), torch.zeros(2, 5), atol=1e-5, rtol=0)
    # Each modality reaches the token.
    for key in obs:
        changed = {**obs, key: obs[key] + 1.0}
        assert (tokenizer(changed) - x).abs().max() > 1e-4, key


def test_tokens_are_per_step():
    """x_t depends on (o_t, p_t) only: changing step 3 leaves the other steps' tokens unchanged."""
    tokenizer = make_tokenizer()
    obs = observations()
    x = tokenizer(obs)
    changed = {k: v.clone() for k, v in obs.items()}
    for v in changed.values():
        v[:, 3] += 1.0
    y = tokenizer(changed)
    torch.testing.assert_close(y[:, [0, 1, 2, 4]], x[:, [0, 1, 2, 4]], rtol=0, atol=0)
    assert (y[:, 3] - x[:, 3]).abs().max() > 1e-3


def test_backbone_chunking_does_not_change_tokens_and_keeps_no_backbone_graph():
    obs = observations(b=2, l=5)
    one = make_tokenizer(chunk=1)
    many = make_tokenizer(chunk=64)
    many.load_state_dict(one.state_dict())
    torch.testing.assert_close(one(obs), many(obs), rtol=1e-5, atol=1e-5)
    one.train()
    assert not one.backbone.trunk.training  # frozen BatchNorm statistics
    one(obs).square().sum().backward()
    assert all(p.grad is None for p in one.backbone.parameters())
    assert all(p.grad is not None for p in one.adapters.parameters())
    assert one.point_cloud.project.weight.grad is not None


@pytest.mark.parametrize("dtype", [torch.float32, torch.float16])  # deployment's encoder output, the cache's rows
def test_image_adapter_standardises_as_eq_feature_standardisation_and_leaves_its_input_alone(dtype):
    torch.manual_seed(0)
    adapter = ImageAdapter((6, 8), 5)
    mean, std = torch.randn(6, 8), torch.rand(6, 8) + 0.5
    adapter.set_feature_statistics(mean, std, frames=10)
    features = torch.randn(2, 3, 6, 8).to(dtype)
    given = features.clone()
    a = adapter.adapter((features.float() - mean) / std)  # (2, 3, M, out)
    expected = adapter.rho((torch.softmax(adapter.score(a), dim=-2) * a).sum(dim=-2))
    torch.testing.assert_close(adapter(features), expected, rtol=1e-6, atol=1e-6)
    assert torch.equal(features, given)


def test_pointnet_is_permutation_invariant():
    encoder = PointNetEncoder(6, (8, 16), 12)
    points = torch.randn(3, 50, 6)
    perm = torch.randperm(50)
    torch.testing.assert_close(encoder(points[:, perm]), encoder(points), rtol=1e-6, atol=1e-6)


def test_image_episodes_train_through_the_dataset(reach_image_dataset_root):
    cfg = config_for(reach_image_dataset_root, max_episode_length=10)
    batch = first_frames_batch(episode_dataset(reach_image_dataset_root, cfg), [0, 1])
    with pytest.raises(ValueError, match="dataset_meta=.* or train without them: standardize_image_features=False"):
        ChronosPolicy(cfg).forward(batch)  # built without its dataset, the policy has no statistics to standardise with
    cfg.standardize_image_features = False
    policy = ChronosPolicy(cfg)
    assert batch["observation.images.top"].shape == (2, 20, 3, 32, 32)
    loss, _ = policy.forward(batch)
    loss.backward()
    assert torch.isfinite(loss)
    assert policy.model.tokenizer.adapters["observation_images_top"].score.weight.grad is not None


@pytest.mark.parametrize(("name", "size"), [("resnet18", (37, 45)), ("resnet18", (240, 320)), ("dinov2_vits14", (28, 42))])
def test_backbone_feature_shape_is_the_trunks(name, size):
    """(M, d_f) of eq. image_features as the config and the cache compute it, against the trunk itself; the input is
    resized inside the encoder, so any camera resolution gives the same features shape."""
    encoder = FrozenImageEncoder(name, None, size)
    assert encoder.feature_shape == backbone_feature_shape(name, size)
    for h, w in [size, (50, 60)]:
        assert encoder(torch.rand(2, 3, h, w)).shape == (2, *encoder.feature_shape)


def test_resize_happens_inside_the_encoder():
    encoder = FrozenImageEncoder("resnet18", None, (64, 64))
    images = torch.rand(1, 3, 128, 128)
    resized = torch.nn.functional.interpolate(images, size=(64, 64), mode="bilinear", antialias=True)
    torch.testing.assert_close(encoder(images), encoder(resized), rtol=0, atol=0)


@pytest.mark.parametrize("name", ["resnet18", "dinov2_vits14"])
def test_pretrained_weights_without_network_name_the_flag(name, tmp_path, monkeypatch):
    monkeypatch.setenv("TORCH_HOME", str(tmp_path))  # no cached torchvision weights
    monkeypatch.setenv("HF_HUB_CACHE", str(tmp_path))  # no cached timm weights (HF_HUB_OFFLINE is set)
    with pytest.raises(RuntimeError, match="--policy.pretrained_backbone_weights=null"):
        FrozenImageEncoder(name, "DEFAULT", (224, 224))

"""State tokens: one token x_t per physical control step (paper, Method, "Modality-agnostic state token
extraction").

    x_t = LN(W_x [g_t^img ; g_t^pc ; g_t^env ; g_t^prop] + b_x)        eq. image_token / pc_token

with g_t^prop = rho_prop(p_t) (eq. prop_feat), g_t^pc = rho_pc(max_i eta_pc(r_{t,i})) (eq. pc_global_feat),
g_t^img = rho_img(Adapter(E_img(o_t))) (eq. image_global) for every camera, and g_t^env the same MLP as
rho_prop applied to low-dimensional object poses (our addition for state-only tasks). The paper fuses one
exteroceptive modality with proprioception; we concatenate whichever the dataset provides.

The frozen image backbone runs without gradients in chunks of C frames (eq. chunk_token_extract), so no
backbone activations are kept for the episode; the adapter, fusion and everything after keep gradients.
"""

import torch
import torch.nn.functional as F
import torchvision
from torch import Tensor, nn


class VectorEncoder(nn.Module):
    """rho_prop of eq. prop_feat: a two-layer MLP with LayerNorm, (..., in_dim) -> (..., out_dim)."""

    def __init__(self, in_dim: int, out_dim: int):
        super().__init__()
        self.net = nn.Sequential(nn.Linear(in_dim, out_dim), nn.GELU(), nn.Linear(out_dim, out_dim), nn.LayerNorm(out_dim))

    def forward(self, v: Tensor) -> Tensor:
        return self.net(v)


class PointNetEncoder(nn.Module):
    """eta_pc, max pooling and rho_pc of eqs. point_local_feat-pc_global_feat: (..., N, d_r) -> (..., out_dim)."""

    def __init__(self, point_dim: int, widths: tuple[int, ...], out_dim: int):
        super().__init__()
        layers: list[nn.Module] = []
        dims = (point_dim, *widths)
        for d_in, d_out in zip(dims[:-1], dims[1:], strict=True):
            layers += [nn.Linear(d_in, d_out), nn.LayerNorm(d_out), nn.GELU()]
        self.point_mlp = nn.Sequential(*layers)
        self.project = nn.Linear(widths[-1], out_dim)

    def forward(self, points: Tensor) -> Tensor:
        local = self.point_mlp(points)  # (..., N, widths[-1])  u_{t,i}
        return self.project(local.amax(dim=-2))  # (..., out_dim)  permutation-invariant pool


IMAGENET_MEAN = (0.485, 0.456, 0.406)
IMAGENET_STD = (0.229, 0.224, 0.225)
DINOV2_TIMM_NAME = "vit_small_patch14_dinov2.lvd142m"
BACKBONE_FEATURE_DIMS = {"resnet18": 512, "dinov2_vits14": 384}
BACKBONE_EXTRA = "lerobot_policy_chronos[dinov2]"


def backbone_feature_shape(name: str, image_size: tuple[int, int]) -> tuple[int, int]:
    """(M, d_f) of eq. image_features for an input of ``image_size`` (h, w): ResNet18 halves each side five
    times (rounding up), DINOv2 ViT-S/14 has one token per 14x14 patch."""
    h, w = image_size
    if name == "resnet18":
        for _ in range(5):
            h, w = -(-h // 2), -(-w // 2)
    elif name == "dinov2_vits14":
        h, w = h // 14, w // 14
    else:
        raise ValueError(f"Unknown vision backbone {name!r}; choose one of {sorted(BACKBONE_FEATURE_DIMS)}.")
    return h * w, BACKBONE_FEATURE_DIMS[name]


class FrozenImageEncoder(nn.Module):
    """E_img of eq. image_features, frozen: (n, 3, H, W) images in [0, 1] -> F_t (n, M, d_f).

    The encoder owns its whole input pipeline, so the feature cache (feature_cache.py) and deployment on raw
    camera images compute the same function: resize to ``image_size`` (bilinear, antialiased), ImageNet
    normalisation, the trunk. Kept in eval mode and called under no_grad.

    Args:
        name: ``resnet18`` (torchvision, without avgpool and fc) or ``dinov2_vits14`` (timm, patch tokens).
        weights: pretrained weights (``"DEFAULT"``, or a torchvision enum name for the ResNet), None for random
            initialisation.
        image_size: (h, w) the images are resized to before the trunk.
        weights_flag: the command-line flag of ``weights`` that the refusal of unloadable weights names.
    """

    def __init__(
        self,
        name: str,
        weights: str | None,
        image_size: tuple[int, int],
        weights_flag: str = "--policy.pretrained_backbone_weights",
    ):
        super().__init__()
        self.name = name
        self.image_size = tuple(image_size)
        self.feature_shape = backbone_feature_shape(name, self.image_size)
        try:
            self.trunk = _build_trunk(name, weights, self.image_size)
        except OSError as error:  # no network and no cached copy of the weights; the download's traceback is dropped
            raise RuntimeError(
                f"Could not load the pretrained weights {weights!r} of the {name} backbone ({error}): no network "
                f"access and no local copy. Use a random frozen initialisation instead: {weights_flag}=null."
            ) from None
        self.trunk.requires_grad_(False)
        self.trunk.eval()
        if name == "resnet18":  # oneDNN runs its CPU convolutions faster on channels-last tensors
            self.trunk.to(memory_format=torch.channels_last)
        self.register_buffer("mean", torch.tensor(IMAGENET_MEAN).view(1, 3, 1, 1), persistent=False)
        self.register_buffer("std", torch.tensor(IMAGENET_STD).view(1, 3, 1, 1), persistent=False)

    def train(self, mode: bool = True):
        super().train(mode)
        self.trunk.eval()
        return self

    @torch.no_grad()
    def forward(self, images: Tensor) -> Tensor:
        if tuple(images.shape[-2:]) != self.image_size:
            images = F.interpolate(images, size=self.image_size, mode="bilinear", antialias=True, align_corners=False)
        images = (images - self.mean) / self.std  # (n, 3, h, w)
        if self.name == "resnet18":
            images = images.contiguous(memory_format=torch.channels_last)
            return self.trunk(images).flatten(2).transpose(1, 2)  # (n, 512, h', w') -> (n, M, 512)
        return self.trunk.forward_features(images)[:, self.trunk.num_prefix_tokens :]  # (n, M, 384) patch tokens


def _build_trunk(name: str, weights: str | None, image_size: tuple[int, int]) -> nn.Module:
    if name == "resnet18":
        resnet = torchvision.models.resnet18(weights=weights)
        return nn.Sequential(*list(resnet.children())[:-2])  # drop avgpool and fc
    try:
        import timm
    except ImportError as error:
        raise ImportError(f"The dinov2_vits14 backbone needs timm: pip install '{BACKBONE_EXTRA}'.") from error
    return timm.create_model(DINOV2_TIMM_NAME, pretrained=weights is not None, num_classes=0, img_size=image_size)


class ImageAdapter(nn.Module):
    """Adapter and rho_img of eq. image_global: F_t standardised per location and channel with the statistics of
    the training frames (eq. feature_standardisation), per-location projection, then attention pooling over the
    M spatial tokens, (..., M, d_f) -> (..., out_dim).

    The statistics are buffers (saved with the checkpoint, so deployment standardises as training did), the
    identity until ``set_feature_statistics``; ``statistics_frames`` counts the frames they came from (0: unset).
    """

    def __init__(self, feature_shape: tuple[int, int], out_dim: int):
        super().__init__()
        self.register_buffer("feature_mean", torch.zeros(feature_shape))
        self.register_buffer("feature_std", torch.ones(feature_shape))
        self.register_buffer("statistics_frames", torch.zeros((), dtype=torch.long))
        self.adapter = nn.Sequential(nn.Linear(feature_shape[1], out_dim), nn.GELU())
        self.score = nn.Linear(out_dim, 1)
        self.rho = nn.Sequential(nn.Linear(out_dim, out_dim), nn.LayerNorm(out_dim))

    def set_feature_statistics(self, mean: Tensor, std: Tensor, frames: int) -> None:
        """mean, std: (M, d_f) of F_t over ``frames`` training frames (feature_cache.feature_statistics)."""
        if mean.shape != self.feature_mean.shape or std.shape != self.feature_std.shape:
            raise ValueError(f"Feature statistics of shape {tuple(mean.shape)} / {tuple(std.shape)} do not fit "
                             f"F_t of shape {tuple(self.feature_mean.shape)}.")
        self.feature_mean.copy_(mean)
        self.feature_std.copy_(std)
        self.statistics_frames.fill_(frames)

    def forward(self, features: Tensor) -> Tensor:
        # (..., M, d_f), standardised in place in one copy: the features of two whole episodes take ~0.2 GB in float32
        standardised = features.to(self.feature_mean.dtype, copy=True).sub_(self.feature_mean).div_(self.feature_std)
        a = self.adapter(standardised.to(self.score.weight.dtype))  # (..., M, out_dim)
        weights = torch.softmax(self.score(a), dim=-2)  # (..., M, 1)
        return self.rho((weights * a).sum(dim=-2))  # (..., out_dim)


class StateTokenizer(nn.Module):
    """phi_eta of eq. state_token: a dict of (B, L, ...) observations -> tokens (B, L, token_dim).

    Args:
        vector_dims: every vector observation (``observation.state`` = p_t, ``observation.environment_state``,
            and any other 1-d feature of the dataset) -> its size; each gets its own rho (eq. prop_feat).
        image_keys: camera feature names; all go through one frozen backbone, each has its own adapter.
        backbone: name of the frozen E_img (``FrozenImageEncoder``); backbone_image_size: its input (h, w).
        point_cloud_key, point_cloud_shape: the (N, d_r) point cloud feature, or None.
        token_dim: d.
        descriptor_dim: size of each descriptor g_t.
        backbone_weights: pretrained weights of the backbone (None: random init).
        perception_chunk_size: C frames per backbone call.
        pointnet_widths: widths of eta_pc.
    """

    def __init__(
        self,
        *,
        vector_dims: dict[str, int],
        image_keys: list[str],
        point_cloud_key: str | None,
        point_cloud_shape: tuple[int, int] | None,
        token_dim: int,
        descriptor_dim: int,
        backbone: str,
        backbone_weights: str | None,
        backbone_image_size: tuple[int, int],
        perception_chunk_size: int,
        pointnet_widths: tuple[int, ...],
    ):
        super().__init__()
        self.vector_keys = list(vector_dims)
        self.image_keys = list(image_keys)
        self.point_cloud_key = point_cloud_key
        self.perception_chunk_size = perception_chunk_size
        # ModuleDict keys may not contain dots.
        self.vectors = nn.ModuleDict({_name(k): VectorEncoder(d, descriptor_dim) for k, d in vector_dims.items()})
        self.point_cloud = (
            PointNetEncoder(point_cloud_shape[1], pointnet_widths, descriptor_dim) if point_cloud_key else None
        )
        self.backbone = (
            FrozenImageEncoder(backbone, backbone_weights, backbone_image_size) if self.image_keys else None
        )
        feature_shape = backbone_feature_shape(backbone, backbone_image_size)  # (M, d_f)
        self.adapters = nn.ModuleDict({_name(k): ImageAdapter(feature_shape, descriptor_dim) for k in self.image_keys})
        n_descriptors = len(self.image_keys) + len(self.vector_keys) + (self.point_cloud is not None)
        self.fuse = nn.Linear(n_descriptors * descriptor_dim, token_dim)  # W_x, b_x
        self.norm = nn.LayerNorm(token_dim)

    def image_adapter(self, key: str) -> ImageAdapter:
        """The adapter (and its feature statistics) of camera ``key``."""
        return self.adapters[_name(key)]

    def image_features(self, images: Tensor) -> Tensor:
        """F_t of eq. image_features for (B, L, 3, H, W) images: (B, L, M, d_f), in no-grad chunks of C frames."""
        frames = images.flatten(0, 1)  # (B*L, 3, H, W)
        features = torch.cat([self.backbone(chunk) for chunk in frames.split(self.perception_chunk_size)])
        return features.unflatten(0, images.shape[:2])  # (B, L, M, d_f), no graph kept

    def forward(self, observations: dict[str, Tensor], image_features: dict[str, Tensor] | None = None) -> Tensor:
        """observations: key -> (B, L, ...). image_features: camera key -> precomputed F_t (B, L, M, d_f) (the
        feature cache); a camera without them is encoded from ``observations``."""
        image_features = image_features or {}
        descriptors = {
            k: self.adapters[_name(k)](image_features[k] if k in image_features else self.image_features(observations[k]))
            for k in self.image_keys
        }  # key -> (B, L, descriptor_dim)
        if self.point_cloud is not None:
            descriptors[self.point_cloud_key] = self.point_cloud(observations[self.point_cloud_key])
        descriptors |= {k: self.vectors[_name(k)](observations[k]) for k in self.vector_keys}
        _check_finite_descriptors(descriptors, observations)
        return self.norm(self.fuse(torch.cat(list(descriptors.values()), dim=-1)))  # (B, L, token_dim)


def _check_finite_descriptors(descriptors: dict[str, Tensor], observations: dict[str, Tensor]) -> None:
    """Finite inputs of any size are encoded (LayerNorms bound the encoders' activations) until float32 arithmetic
    overflows inside an encoder (the squares in a LayerNorm's variance pass float32's 3.4e38 once the values pass
    about 1e19); that input is refused by name."""
    for key, descriptor in descriptors.items():
        if not bool(torch.isfinite(descriptor).all()):
            largest = f" (largest |value| {float(observations[key].abs().max()):.3g})" if key in observations else ""
            raise ValueError(
                f"`{key}` overflows float32 in the state token{largest}: its encoding is NaN or inf. The policy "
                "takes observations normalised by the dataset statistics, of order 1: check the sensor, the "
                "preprocessor and the statistics."
            )


def _name(key: str) -> str:
    return key.replace(".", "_")

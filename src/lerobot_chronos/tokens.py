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


class FrozenResNetBackbone(nn.Module):
    """E_img of eq. image_features: a frozen torchvision ResNet18 trunk, (n, 3, h, w) -> (n, M, 512).

    Kept in eval mode (its BatchNorm statistics never change) and called under no_grad.
    """

    feature_dim = 512

    def __init__(self, weights: str | None):
        super().__init__()
        resnet = torchvision.models.resnet18(weights=weights)
        self.trunk = nn.Sequential(*list(resnet.children())[:-2])  # drop avgpool and fc
        self.trunk.requires_grad_(False)
        self.trunk.eval()

    def train(self, mode: bool = True):
        super().train(mode)
        self.trunk.eval()
        return self

    @torch.no_grad()
    def forward(self, images: Tensor) -> Tensor:
        fmap = self.trunk(images)  # (n, 512, h', w')
        return fmap.flatten(2).transpose(1, 2)  # (n, M = h'w', 512)


class ImageAdapter(nn.Module):
    """Adapter and rho_img of eq. image_global: per-location projection, then attention pooling over the
    M spatial tokens, (n, M, d_f) -> (n, out_dim)."""

    def __init__(self, feature_dim: int, out_dim: int):
        super().__init__()
        self.adapter = nn.Sequential(nn.Linear(feature_dim, out_dim), nn.GELU())
        self.score = nn.Linear(out_dim, 1)
        self.rho = nn.Sequential(nn.Linear(out_dim, out_dim), nn.LayerNorm(out_dim))

    def forward(self, features: Tensor) -> Tensor:
        a = self.adapter(features)  # (n, M, out_dim)
        weights = torch.softmax(self.score(a), dim=1)  # (n, M, 1)
        return self.rho((weights * a).sum(dim=1))  # (n, out_dim)


class StateTokenizer(nn.Module):
    """phi_eta of eq. state_token: a dict of (B, L, ...) observations -> tokens (B, L, token_dim).

    Args:
        vector_dims: every vector observation (``observation.state`` = p_t, ``observation.environment_state``,
            and any other 1-d feature of the dataset) -> its size; each gets its own rho (eq. prop_feat).
        image_keys: camera feature names; all go through one frozen backbone, each has its own adapter.
        point_cloud_key, point_cloud_shape: the (N, d_r) point cloud feature, or None.
        token_dim: d.
        descriptor_dim: size of each descriptor g_t.
        backbone_weights: torchvision weights for the ResNet18 (None: random init).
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
        backbone_weights: str | None,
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
        self.backbone = FrozenResNetBackbone(backbone_weights) if self.image_keys else None
        self.adapters = nn.ModuleDict(
            {_name(k): ImageAdapter(FrozenResNetBackbone.feature_dim, descriptor_dim) for k in self.image_keys}
        )
        n_descriptors = len(self.image_keys) + len(self.vector_keys) + (self.point_cloud is not None)
        self.fuse = nn.Linear(n_descriptors * descriptor_dim, token_dim)  # W_x, b_x
        self.norm = nn.LayerNorm(token_dim)

    def _image_descriptor(self, key: str, images: Tensor) -> Tensor:
        """(B, L, 3, h, w) -> (B, L, descriptor_dim), backbone in no-grad chunks of C frames."""
        b, l = images.shape[:2]
        frames = images.flatten(0, 1)  # (B*L, 3, h, w)
        features = torch.cat(
            [self.backbone(chunk) for chunk in frames.split(self.perception_chunk_size)]
        )  # (B*L, M, 512), no graph kept
        return self.adapters[_name(key)](features).unflatten(0, (b, l))  # (B, L, descriptor_dim)

    def forward(self, observations: dict[str, Tensor]) -> Tensor:
        descriptors = [self._image_descriptor(k, observations[k]) for k in self.image_keys]
        if self.point_cloud is not None:
            descriptors.append(self.point_cloud(observations[self.point_cloud_key]))
        descriptors += [self.vectors[_name(k)](observations[k]) for k in self.vector_keys]
        return self.norm(self.fuse(torch.cat(descriptors, dim=-1)))  # (B, L, token_dim)


def _name(key: str) -> str:
    return key.replace(".", "_")

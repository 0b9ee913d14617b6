"""The frozen image-feature cache: E_img(o_t) computed once per frame, so a training step neither decodes video
nor runs the backbone.

The image backbone is frozen (eq. image_features), so its output F_t for a recorded frame is a constant.
``lerobot-chronos-cache-features`` computes it for every frame of a camera dataset and writes a derived copy:

    <output>/                     the dataset without its cameras (LeRobot's ``dataset_tools.remove_feature``)
    <output>/image_features/
        manifest.json             backbone, weights, image size, seed, feature shape, cameras, episode lengths,
                                  and the source dataset with its fingerprint (``source_fingerprint``)
        backbone.safetensors      the frozen backbone's weights (so a random initialisation is reproduced exactly)
        <camera key>.safetensors  ``features``: (total_frames, M, d_f) float16; row i is the frame whose index is i

The command's backbone, weights and image size default to ``ChronosConfig``'s, so the training command it prints,
``lerobot-train --policy.type=chronos --dataset.root=<output>``, needs no backbone flag. ``ChronosPolicy`` finds
the manifest through the dataset's metadata, checks it against its config, declares the cached cameras as its
VISUAL inputs (so the checkpoint deploys on raw camera images, the env's pixels), loads the backbone from
``backbone.safetensors`` and reads each episode's rows of features in ``forward``.

Every file is checked when the policy opens the cache, before any training step: the manifest's fields and types,
each safetensors file's header (readable, not truncated, the dtype and shape the manifest implies), the backbone's
tensors and the features' statistics. A damaged file is refused with a ValueError naming it, what is wrong and the
command that rebuilds the cache (``rebuild_command``).

Deviation from LeRobot's usual place for a derived per-frame feature (a parquet column added with
``dataset_tools.add_features``): LeRobot returns such columns through Python lists, which for a whole-episode
window of (M, d_f) arrays takes tens of seconds per sample; a safetensors file is read as one slice per episode.
"""

import argparse
import hashlib
import json
import logging
import reprlib
import shlex
import sys
import time
import types
from dataclasses import asdict, dataclass, fields
from importlib.metadata import version
from pathlib import Path
from typing import get_args, get_origin, get_type_hints

import torch
from lerobot.configs.types import FeatureType, PolicyFeature
from safetensors import SafetensorError, safe_open
from safetensors.torch import load_file, save_file
from torch import Tensor
from tqdm import tqdm

from lerobot_chronos.configuration_chronos import ChronosConfig
from lerobot_chronos.staging import staged_directory
from lerobot_chronos.tokens import BACKBONE_FEATURE_DIMS, FrozenImageEncoder, backbone_feature_shape
from lerobot_chronos.video_backend import lerobot_fallback_unlogged, video_backend

CACHE_DIR = "image_features"
MANIFEST_FILE = "manifest.json"
BACKBONE_FILE = "backbone.safetensors"
CACHE_COMMAND = "lerobot-chronos-cache-features"
FEATURES_TENSOR = "features"  # the one tensor of a camera's file
FEATURES_DTYPE = "F16"  # safetensors' name of torch.float16
# eq. feature_standardisation: the floor of a (location, channel)'s deviation. Most of a random ResNet18's features
# barely move over a static scene (median deviation 0.02 on put_back_long); divided by so small a deviation, the
# video codec's artefacts in the training frames grow to the size of real motion and the policy learns to read
# them, which the camera at deployment does not show (benchmarks/feature_codec_gap.py measures the ratio).
FEATURE_STD_FLOOR = 0.1
STATISTICS_ROWS = 1024  # cached frames per read when computing the statistics
# Frames the estimate of eq. feature_standardisation without a cache reads, and the fewest it accepts
# (estimated_feature_statistics; their accuracy is measured in docs/method.md, eq. feature_standardisation).
STATISTICS_SAMPLE_FRAMES = 500
STATISTICS_MIN_FRAMES = 100
POLICY_DEFAULTS = {f.name: f.default for f in fields(ChronosConfig)}  # the cache command's defaults


@dataclass(frozen=True)
class CacheManifest:
    """What a cache was computed from; a policy trains on it only if its config asks for exactly this."""

    backbone: str
    pretrained_backbone_weights: str | None
    backbone_image_size: tuple[int, int]
    seed: int  # of a random backbone initialisation
    feature_shape: tuple[int, int]  # (M, d_f)
    cameras: dict[str, tuple[int, int, int]]  # camera key -> (C, H, W) of the recorded images
    source_repo_id: str
    source_root: str
    source_fingerprint: str  # source_fingerprint() of the dataset the cache was computed from
    total_frames: int
    episode_starts: list[int]  # global index of each episode's first frame
    episode_lengths: list[int]
    package_version: str

    @classmethod
    def read(cls, path: Path) -> "CacheManifest":
        """Parse a manifest, refusing one that is missing, does not parse, lacks or adds a field, holds a value of the
        wrong type, or a feature shape its backbone does not compute."""
        if not path.is_file():
            raise _damaged(path, "is missing")
        try:
            raw = json.loads(path.read_bytes())
        except (UnicodeDecodeError, json.JSONDecodeError) as error:
            raise _damaged(path, f"does not parse as JSON ({error})") from error
        if not isinstance(raw, dict):
            raise _damaged(path, f"holds a JSON {type(raw).__name__}, not an object")
        hints = get_type_hints(cls)
        written_by = f"lerobot_policy_chronos {raw.get('package_version', '(unknown)')}"
        missing, unknown = [k for k in hints if k not in raw], sorted(set(raw) - set(hints))
        if missing or unknown:
            raise _damaged(
                path, f"does not have the fields of this version's manifest (missing: {missing}, unknown: {unknown}): "
                f"it was written by {written_by} in another format, or edited",
            )
        wrong = [f"{k}={reprlib.repr(raw[k])} (expected {_type_name(hint)})" for k, hint in hints.items()
                 if not _conforms(raw[k], hint)]
        if wrong:
            raise _damaged(path, f"has values of the wrong type: {', '.join(wrong)}")
        raw["backbone_image_size"] = tuple(raw["backbone_image_size"])
        raw["feature_shape"] = tuple(raw["feature_shape"])
        raw["cameras"] = {k: tuple(v) for k, v in raw["cameras"].items()}
        manifest = cls(**raw)
        if manifest.backbone not in BACKBONE_FEATURE_DIMS:
            known = sorted(BACKBONE_FEATURE_DIMS)
            raise _damaged(path, f"names the backbone {manifest.backbone!r}; this version knows {known}")
        computed = backbone_feature_shape(manifest.backbone, manifest.backbone_image_size)
        if manifest.feature_shape != computed:
            raise _damaged(
                path, f"gives feature_shape {list(manifest.feature_shape)}, but {manifest.backbone} at image size "
                f"{list(manifest.backbone_image_size)} computes (M, d_f) = {list(computed)}",
            )
        return manifest

    def write(self, path: Path) -> None:
        path.write_text(json.dumps(asdict(self), indent=2) + "\n")


class FeatureCache:
    """Read side of a cache, used by ``ChronosPolicy`` during training.

    Opening it reads the manifest and checks the header of every file against it; ``load_backbone`` and
    ``feature_statistics`` check the values they read. Each refusal is a ValueError naming the file, what is wrong
    and ``rebuild_command``.
    """

    def __init__(self, root: Path):
        self.root = Path(root)
        self.manifest = m = CacheManifest.read(self.root / CACHE_DIR / MANIFEST_FILE)
        self._tensor_headers(self.root / CACHE_DIR / BACKBONE_FILE)  # its tensors are checked by load_backbone
        expected = {FEATURES_TENSOR: (FEATURES_DTYPE, (m.total_frames, *m.feature_shape))}
        for key in m.cameras:
            path = self._camera_file(key)
            found = self._tensor_headers(path)
            if found != expected:
                raise self._damaged(
                    path, f"holds {found} (name: (dtype, shape)); expected {expected}: one float16 (M, d_f) row of "
                    f"F_t for each of the manifest's {m.total_frames} frames",
                )

    @classmethod
    def find(cls, dataset_meta) -> "FeatureCache | None":
        """The cache of a dataset (LeRobotDatasetMetadata), or None if the dataset has no ``image_features/``."""
        root = getattr(dataset_meta, "root", None)
        if root is None or not (Path(root) / CACHE_DIR).is_dir():
            return None
        return cls(root)

    def camera_features(self) -> dict[str, PolicyFeature]:
        """The cached cameras as the VISUAL input features the policy deploys with."""
        cameras = self.manifest.cameras
        return {key: PolicyFeature(type=FeatureType.VISUAL, shape=shape) for key, shape in cameras.items()}

    def check(self, config, dataset_meta) -> None:
        """Refuse a cache made for another backbone, weights, image size or dataset, naming the fix."""
        m = self.manifest
        asked = (config.vision_backbone, config.pretrained_backbone_weights, tuple(config.backbone_image_size))
        built = (m.backbone, m.pretrained_backbone_weights, m.backbone_image_size)
        if asked != built:
            raise ValueError(
                f"The feature cache in {self.root} was built with backbone={m.backbone}, "
                f"weights={m.pretrained_backbone_weights}, image size={list(m.backbone_image_size)}, but the policy "
                f"config asks for backbone={asked[0]}, weights={asked[1]}, image size={list(asked[2])}. Train with "
                f"--policy.vision_backbone={m.backbone} --policy.pretrained_backbone_weights="
                f"{m.pretrained_backbone_weights or 'null'} "
                f"--policy.backbone_image_size='{list(m.backbone_image_size)}'"
                f", or rebuild the cache with {CACHE_COMMAND} and the config's settings."
            )
        starts, lengths = _episode_layout(dataset_meta)
        if dataset_meta.total_frames != m.total_frames or (starts, lengths) != (m.episode_starts, m.episode_lengths):
            raise ValueError(
                f"The feature cache in {self.root} was built for {m.total_frames} frames in {len(m.episode_lengths)} "
                f"episodes of {m.source_repo_id}, but the dataset there has {dataset_meta.total_frames} frames in "
                f"{len(lengths)} episodes. Rebuild the cache from the dataset as it is now: "
                f"{rebuild_command(self.root, m)}"
            )
        for key, shape in m.cameras.items():
            declared = config.input_features.get(key)
            if declared is not None and (declared.type is not FeatureType.VISUAL or tuple(declared.shape) != shape):
                raise ValueError(
                    f"The policy config declares `{key}` as {declared}, but the cache holds {shape} images for it."
                )

    def load_backbone(self, encoder: FrozenImageEncoder) -> None:
        """Give the policy's frozen backbone the exact weights that computed the cache, refusing a file whose
        tensors are not the trunk's (names, dtypes, shapes) or are not finite."""
        path = self.root / CACHE_DIR / BACKBONE_FILE
        state = load_file(path)
        expected = {k: (v.dtype, tuple(v.shape)) for k, v in encoder.trunk.state_dict().items()}
        found = {k: (v.dtype, tuple(v.shape)) for k, v in state.items()}
        if found != expected:
            missing, unexpected = sorted(set(expected) - set(found)), sorted(set(found) - set(expected))
            wrong = [(k, found[k], expected[k]) for k in sorted(set(found) & set(expected)) if found[k] != expected[k]]
            raise self._damaged(
                path, f"does not hold the {self.manifest.backbone} trunk's tensors: missing={missing[:10]} "
                f"unexpected={unexpected[:10]} wrong (name, found, expected dtype and shape)={wrong[:10]}",
            )
        not_finite = [k for k, v in state.items() if v.is_floating_point() and not bool(v.isfinite().all())]
        if not_finite:
            raise self._damaged(path, f"holds NaN or inf values in {not_finite[:10]}")
        encoder.trunk.load_state_dict(state, strict=True)

    def feature_statistics(self, key: str) -> tuple[Tensor, Tensor]:
        """Mean and standard deviation (M, d_f) of F_t over every cached frame of camera ``key``
        (eq. feature_standardisation), refused unless finite."""
        path = self._camera_file(key)
        with safe_open(path, framework="pt") as f:
            rows = f.get_slice(FEATURES_TENSOR)
            total = self.manifest.total_frames
            mean, std = feature_statistics(rows[i : i + STATISTICS_ROWS] for i in range(0, total, STATISTICS_ROWS))
        not_finite = ~(mean.isfinite() & std.isfinite())  # (M, d_f)
        if bool(not_finite.any()):
            first = tuple(not_finite.nonzero()[0].tolist())
            raise self._damaged(
                path, f"holds NaN or inf features: their mean or deviation over the {total} frames is not finite at "
                f"{int(not_finite.sum())} of {not_finite.numel()} (location, channel) entries, the first {first}: "
                f"mean {float(mean[first])}, deviation {float(std[first])}",
            )
        return mean, std

    def episode_features(self, episode_index: Tensor, horizon: int) -> dict[str, Tensor]:
        """F_t of every step of B whole episodes: camera key -> (B, horizon, M, d_f) float16, from t = 0, zeros past
        each episode's end. episode_index: (B,) the episodes' indices in the dataset."""
        m = self.manifest
        out = {}
        for key in m.cameras:
            features = torch.zeros(len(episode_index), horizon, *m.feature_shape, dtype=torch.float16)
            with safe_open(self._camera_file(key), framework="pt") as f:
                rows = f.get_slice(FEATURES_TENSOR)
                for b, episode in enumerate(episode_index.tolist()):
                    start, length = m.episode_starts[episode], min(m.episode_lengths[episode], horizon)
                    features[b, :length] = rows[start : start + length]
            out[key] = features
        return out

    def _camera_file(self, key: str) -> Path:
        return self.root / CACHE_DIR / f"{key}.safetensors"

    def _tensor_headers(self, path: Path) -> dict[str, tuple[str, tuple[int, ...]]]:
        """name -> (dtype, shape) of every tensor of a safetensors file, from its header; refuses a file that is
        missing, truncated or not safetensors (safetensors checks that the header covers the file exactly)."""
        if not path.is_file():
            raise self._damaged(path, "is missing")
        try:
            with safe_open(path, framework="pt") as f:
                slices = {name: f.get_slice(name) for name in f.keys()}
                return {name: (s.get_dtype(), tuple(s.get_shape())) for name, s in slices.items()}
        except SafetensorError as error:
            raise self._damaged(
                path, f"is not a readable safetensors file ({error}): it is truncated or corrupted"
            ) from error

    def _damaged(self, path: Path, problem: str) -> ValueError:
        return _damaged(path, problem, self.manifest)


def cache_command_line(
    repo_id: str, root, output_root, backbone: str, weights: str | None, image_size, seed: int = 0
) -> str:
    """The CACHE_COMMAND line that caches the dataset ``repo_id`` at ``root`` into ``output_root`` with these
    backbone settings, every one spelled out (a random initialisation: ``--pretrained-backbone-weights null`` and
    its ``--seed``)."""
    args = ["--repo-id", repo_id, "--root", str(root), "--backbone", backbone, "--image-size", *map(str, image_size),
            "--pretrained-backbone-weights", "null" if weights is None else weights]
    if weights is None:
        args += ["--seed", str(seed)]
    return f"{CACHE_COMMAND} {shlex.join(args)} --output-root {shlex.quote(str(output_root))}"


def rebuild_command(root: Path, manifest: CacheManifest | None = None) -> str:
    """The CACHE_COMMAND line that writes the cache at ``root`` again from its manifest's source and settings;
    without a readable manifest, the source is left as placeholders."""
    if manifest is None:
        return (f"{CACHE_COMMAND} --repo-id <source repo id> --root <source dataset root> "
                f"--output-root {shlex.quote(str(root))} --overwrite")
    m = manifest
    command = cache_command_line(m.source_repo_id, m.source_root, root, m.backbone, m.pretrained_backbone_weights,
                                 m.backbone_image_size, m.seed)
    return f"{command} --overwrite"


def train_command_line(output_repo_id: str, output_root, manifest: CacheManifest) -> str:
    """The ``lerobot-train`` line that trains Chronos on a cache: the backbone flags only where the cache differs from
    ChronosConfig's defaults (none for a cache built with the command's defaults)."""
    m = manifest
    settings = {"vision_backbone": m.backbone, "pretrained_backbone_weights": m.pretrained_backbone_weights,
                "backbone_image_size": tuple(m.backbone_image_size)}
    flags = [f"--policy.{k}={_cli_value(v)}" for k, v in settings.items() if v != POLICY_DEFAULTS[k]]
    args = ["lerobot-train", "--policy.type=chronos", *flags, f"--dataset.repo_id={output_repo_id}",
            f"--dataset.root={output_root}", "--policy.push_to_hub=false"]
    return shlex.join(args)


def cache_repo_id(repo_id: str) -> str:
    """The repo id of a cache of ``repo_id`` unless one is given."""
    return f"{repo_id}_image_features"


def _cli_value(value) -> str:
    """A config value as draccus parses it from the command line."""
    if value is None:
        return "null"
    return f"[{','.join(map(str, value))}]" if isinstance(value, tuple) else str(value)


def source_fingerprint(meta) -> str:
    """sha256 of what a cache is computed from, in a LeRobotDatasetMetadata: the repo id, the frame count, the
    episode table (the bytes of ``meta/episodes/``) and the size of every data and video file (where the camera
    frames are). A copy of the dataset moved to another root keeps its fingerprint."""
    root = Path(meta.root)
    digest = hashlib.sha256(json.dumps([meta.repo_id, meta.total_frames]).encode())
    for path in sorted((root / "meta" / "episodes").rglob("*")):
        if path.is_file():
            digest.update(path.relative_to(root).as_posix().encode() + b"\0" + path.read_bytes())
    sizes = {
        path.relative_to(root).as_posix(): path.stat().st_size
        for folder in ("data", "videos") for path in sorted((root / folder).rglob("*")) if path.is_file()
    }
    digest.update(json.dumps(sizes, sort_keys=True).encode())
    return digest.hexdigest()


def _damaged(path: Path, problem: str, manifest: CacheManifest | None = None) -> ValueError:
    """The refusal of a cache file: the file, what is wrong, and the command that rebuilds the whole cache
    (``path`` is <root>/image_features/<file>)."""
    return ValueError(f"{path} {problem}. Rebuild the cache: {rebuild_command(path.parent.parent, manifest)}")


def _conforms(value, hint) -> bool:
    """Whether a parsed JSON value has a manifest field's type (a tuple is a JSON list of that length)."""
    origin, args = get_origin(hint), get_args(hint)
    if origin is types.UnionType:
        return any(_conforms(value, arg) for arg in args)
    if origin is tuple:
        return isinstance(value, list) and len(value) == len(args) and all(map(_conforms, value, args))
    if origin is list:
        return isinstance(value, list) and all(_conforms(v, args[0]) for v in value)
    if origin is dict:
        key_hint, value_hint = args
        return isinstance(value, dict) and all(
            _conforms(k, key_hint) and _conforms(v, value_hint) for k, v in value.items()
        )
    return isinstance(value, hint) and not isinstance(value, bool)  # JSON true is not an int


def _type_name(hint) -> str:
    return str(hint) if get_origin(hint) else hint.__name__


def feature_statistics(chunks, floor: float = FEATURE_STD_FLOOR) -> tuple[Tensor, Tensor]:
    """Mean and standard deviation (M, d_f) over the frames of an iterable of (n, M, d_f) chunks of F_t, summed in
    float64; the deviation is floored at ``floor`` (FEATURE_STD_FLOOR: see there why)."""
    count, total, squares = 0, 0.0, 0.0
    for chunk in chunks:
        chunk = chunk.to(torch.float64)
        count, total, squares = count + len(chunk), total + chunk.sum(0), squares + chunk.square().sum(0)
    mean = total / count
    std = (squares / count - mean.square()).clamp_min(0).sqrt()
    return mean.float(), std.clamp_min(floor).float()


def estimated_feature_statistics(
    config: ChronosConfig, dataset_meta, encoder: FrozenImageEncoder
) -> tuple[dict[str, tuple[Tensor, Tensor]], int]:
    """eq. feature_standardisation without a cache: mean and deviation (M, d_f) of F_t of every camera of ``config``
    over STATISTICS_SAMPLE_FRAMES frames evenly spaced over the dataset of ``dataset_meta`` (every frame of a smaller
    one), encoded by ``encoder`` in chunks of ``perception_chunk_size``. Nothing is drawn at random: the estimate is a
    function of the dataset and the backbone. F_t is rounded to float16 as in the cache, so on a dataset of at most
    STATISTICS_SAMPLE_FRAMES frames it is the cache's statistics. Returns (camera key -> (mean, std), frames read).

    A dataset of fewer than STATISTICS_MIN_FRAMES frames is refused with the cache command, whose statistics are
    exact over every frame.
    """
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    total, repo_id, root = dataset_meta.total_frames, dataset_meta.repo_id, Path(dataset_meta.root)
    if total < STATISTICS_MIN_FRAMES:
        output_root = root.with_name(f"{root.name}_image_features")
        command = cache_command_line(repo_id, root, output_root, config.vision_backbone,
                                     config.pretrained_backbone_weights, config.backbone_image_size)
        raise ValueError(
            f"Chronos standardises the frozen image features with their statistics over the training frames "
            f"(eq. feature_standardisation) and estimates them, without a feature cache, from at least "
            f"{STATISTICS_MIN_FRAMES} frames; {repo_id} at {root} has {total}. Compute them over every frame with the "
            f"cache: {command}, then train with --dataset.repo_id={cache_repo_id(repo_id)} "
            f"--dataset.root={output_root}; or train without them: --policy.standardize_image_features=false."
        )
    count, cameras = min(total, STATISTICS_SAMPLE_FRAMES), list(config.image_features)
    logger = logging.getLogger(__name__)
    logger.info(
        f"Reading {count} of {total} frames for the statistics of the frozen features of {cameras} "
        f"(eq. feature_standardisation); {CACHE_COMMAND} computes them over every frame, once."
    )
    start = time.monotonic()
    dataset = LeRobotDataset(repo_id, root=root, video_backend=video_backend())
    # Evenly spaced global frame indices, distinct since count <= total.
    frames = torch.linspace(0, total - 1, count, dtype=torch.float64).round().long().tolist()
    features: dict[str, list[Tensor]] = {key: [] for key in cameras}
    for i in range(0, count, config.perception_chunk_size):
        items = [dataset[index] for index in frames[i : i + config.perception_chunk_size]]
        for key in cameras:
            features[key].append(encoder(torch.stack([item[key] for item in items])).half())  # (n, M, d_f)
    statistics = {key: feature_statistics(chunks) for key, chunks in features.items()}
    logger.info(f"Feature statistics estimated from {count} of {total} frames in {time.monotonic() - start:.0f} s.")
    return statistics, count


def build_feature_cache(
    repo_id: str,
    root: Path,
    output_root: Path,
    *,
    output_repo_id: str | None = None,
    backbone: str = POLICY_DEFAULTS["vision_backbone"],
    pretrained_backbone_weights: str | None = POLICY_DEFAULTS["pretrained_backbone_weights"],
    backbone_image_size: tuple[int, int] = POLICY_DEFAULTS["backbone_image_size"],
    seed: int = 0,
    batch_size: int = 32,
    num_workers: int = 1,
    overwrite: bool = False,
    progress: bool = True,
) -> CacheManifest:
    """Compute E_img for every frame of every camera of a dataset and write the derived copy (module docstring).

    The backbone, its weights and image size default to ChronosConfig's. ``output_root`` is written whole or not at
    all; an existing one is replaced only with ``overwrite`` (the refusal says whether it is a cache of the same
    source, by ``source_fingerprint``). A random backbone (``pretrained_backbone_weights=None``) is initialised from
    ``seed``. ``progress`` shows a progress bar.
    """
    from lerobot.datasets.dataset_tools import remove_feature
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    output_root = Path(output_root).expanduser().resolve()
    source = LeRobotDataset(repo_id, root=root, video_backend=video_backend())
    fingerprint = source_fingerprint(source.meta)
    if output_root.exists() and not overwrite:  # checked again when the copy is moved into place
        raise FileExistsError(_kept_output(output_root, source.meta, fingerprint))
    cameras = list(source.meta.camera_keys)
    if not cameras:
        raise ValueError(f"{root} has no camera features (observation.images.*): there is nothing to cache.")
    if Path(source.root).resolve() == output_root:
        raise ValueError("The cache is a derived copy of the dataset: choose an --output-root other than --root.")
    with torch.random.fork_rng():
        torch.manual_seed(seed)
        encoder = FrozenImageEncoder(
            backbone, pretrained_backbone_weights, backbone_image_size, weights_flag="--pretrained-backbone-weights"
        )

    total = source.meta.total_frames
    features = {key: torch.empty(total, *encoder.feature_shape, dtype=torch.float16) for key in cameras}
    filled = torch.zeros(total, dtype=torch.bool)
    loader = torch.utils.data.DataLoader(source, batch_size=batch_size, num_workers=num_workers, shuffle=False)
    for batch in tqdm(loader, desc=f"caching {backbone} features", unit="batch", disable=not progress):
        index = batch["index"]
        for key in cameras:
            images = batch[key]  # (n, 3, H, W) float in [0, 1]
            if images.dim() != 4 or images.shape[1] != 3 or not images.is_floating_point():
                raise ValueError(
                    f"`{key}` frames must be (3, H, W) float images, got {tuple(images.shape[1:])} {images.dtype}."
                )
            features[key][index] = encoder(images).to(torch.float16)
        filled[index] = True
    if not bool(filled.all()):
        raise ValueError(f"The dataset's frame indices are not 0..{total - 1}; cannot map cache rows to frames.")

    episode_starts, episode_lengths = _episode_layout(source.meta)
    manifest = CacheManifest(
        backbone=backbone,
        pretrained_backbone_weights=pretrained_backbone_weights,
        backbone_image_size=tuple(backbone_image_size),
        seed=seed,
        feature_shape=encoder.feature_shape,
        cameras={key: _chw(source.meta.features[key]["shape"]) for key in cameras},
        source_repo_id=repo_id,
        source_root=str(Path(source.root).resolve()),
        source_fingerprint=fingerprint,
        total_frames=total,
        episode_starts=episode_starts,
        episode_lengths=episode_lengths,
        package_version=version("lerobot_policy_chronos"),
    )
    with staged_directory(output_root, overwrite) as staging:
        with lerobot_fallback_unlogged():  # the copy it opens takes no video_backend (it has no videos)
            remove_feature(source, cameras, output_dir=staging, repo_id=output_repo_id or cache_repo_id(repo_id))
        cache_dir = staging / CACHE_DIR
        cache_dir.mkdir()
        for key in cameras:
            save_file({FEATURES_TENSOR: features[key]}, cache_dir / f"{key}.safetensors")
        save_file({k: v.contiguous() for k, v in encoder.trunk.state_dict().items()}, cache_dir / BACKBONE_FILE)
        manifest.write(cache_dir / MANIFEST_FILE)
    return manifest


def _kept_output(output_root: Path, meta, fingerprint: str) -> str:
    """Why an existing --output-root is refused without --overwrite: what it holds, against the dataset to cache."""
    this = f"{meta.repo_id} at {Path(meta.root).resolve()} ({meta.total_frames} frames, fingerprint {fingerprint[:12]})"
    if not (output_root / CACHE_DIR).is_dir():
        return (
            f"{output_root} already exists and is not a feature cache. Choose another --output-root, or pass "
            "--overwrite to replace it."
        )
    try:
        built = CacheManifest.read(output_root / CACHE_DIR / MANIFEST_FILE)
    except ValueError:
        return (
            f"{output_root} already exists: a feature cache whose {MANIFEST_FILE} cannot be read, so what it was built "
            "from is unknown. Choose another --output-root, or pass --overwrite to replace it."
        )
    if built.source_fingerprint == fingerprint:
        return (
            f"{output_root} already exists: a feature cache of this dataset, {this}. Pass --overwrite to rebuild it, "
            "or choose another --output-root."
        )
    return (
        f"{output_root} already exists: a feature cache built from another source, {built.source_repo_id} at "
        f"{built.source_root} ({built.total_frames} frames, fingerprint {built.source_fingerprint[:12]}), not {this}. "
        "Choose another --output-root, or pass --overwrite to replace it."
    )


def _episode_layout(meta) -> tuple[list[int], list[int]]:
    """(first global frame index, length) of every episode of a LeRobotDatasetMetadata."""
    return [int(i) for i in meta.episodes["dataset_from_index"]], [int(n) for n in meta.episodes["length"]]


def _chw(shape) -> tuple[int, int, int]:
    """LeRobot stores camera shapes as (H, W, C); policies see (C, H, W)."""
    h, w, c = shape
    return (c, h, w)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog=CACHE_COMMAND, description=__doc__.split("\n\n")[0])
    parser.add_argument("--repo-id", required=True, help="the camera dataset (e.g. local/aloha_transfer_cube_top)")
    parser.add_argument("--root", type=Path, default=None, help="its local root (default: LeRobot's cache)")
    parser.add_argument("--output-root", type=Path, required=True, help="where the derived copy is written")
    parser.add_argument(
        "--output-repo-id", default=None, help="repo id of the copy (default: <repo-id>_image_features)"
    )
    parser.add_argument("--backbone", default=POLICY_DEFAULTS["vision_backbone"], choices=sorted(BACKBONE_FEATURE_DIMS),
                        help="default: ChronosConfig's, %(default)s")
    parser.add_argument(
        "--pretrained-backbone-weights", default=POLICY_DEFAULTS["pretrained_backbone_weights"],
        type=lambda value: None if value == "null" else value,
        help="'DEFAULT' for the backbone's pretrained weights (downloaded, or from the local torch/timm cache), null "
        "for a random frozen initialisation from --seed (default: ChronosConfig's, %(default)s)",
    )
    parser.add_argument("--image-size", type=int, nargs=2, default=POLICY_DEFAULTS["backbone_image_size"],
                        metavar=("H", "W"), help="default: ChronosConfig's, %(default)s")
    parser.add_argument("--seed", type=int, default=0, help="seed of a random backbone initialisation")
    parser.add_argument("--batch-size", type=int, default=32)
    parser.add_argument("--num-workers", type=int, default=1)
    parser.add_argument("--overwrite", action="store_true", help="replace --output-root once the new copy is complete")
    args = parser.parse_args(argv)
    try:
        manifest = build_feature_cache(
            args.repo_id, args.root, args.output_root, output_repo_id=args.output_repo_id, backbone=args.backbone,
            pretrained_backbone_weights=args.pretrained_backbone_weights, backbone_image_size=tuple(args.image_size),
            seed=args.seed, batch_size=args.batch_size, num_workers=args.num_workers, overwrite=args.overwrite,
        )
    except (FileExistsError, ValueError, RuntimeError) as error:
        print(f"{CACHE_COMMAND}: {error}", file=sys.stderr)
        return 1
    size = "x".join(map(str, manifest.backbone_image_size))
    weights = manifest.pretrained_backbone_weights or "random"
    output_repo_id = args.output_repo_id or cache_repo_id(args.repo_id)
    print(
        f"cached {manifest.total_frames} frames of {list(manifest.cameras)} with {manifest.backbone} "
        f"({weights} weights, {size}) into {args.output_root}; train with:\n"
        f"{train_command_line(output_repo_id, args.output_root, manifest)}"
    )
    return 0

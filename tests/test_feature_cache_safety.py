"""Opening a feature cache, as lerobot-train does through ChronosPolicy: a missing, truncated or corrupted file, a
camera file of the wrong dtype or shape, a backbone file that is not the trunk's, features that are not finite and a
manifest that does not parse or does not hold this version's fields are each refused before any training step, with a
ValueError naming the file, what is wrong and the command that rebuilds the cache (and that command rebuilds it). The
cache command keeps an existing cache unless given --overwrite, and says whether it was built from the same source."""

import io
import json
import os
import re
import shlex
import shutil
from importlib.metadata import version
from pathlib import Path

import pytest
import torch
from lerobot.datasets import LeRobotDatasetMetadata
from safetensors.torch import load, load_file, save

from lerobot_chronos.feature_cache import (
    BACKBONE_FILE,
    CACHE_COMMAND,
    CACHE_DIR,
    MANIFEST_FILE,
    CacheManifest,
    main,
    rebuild_command,
    source_fingerprint,
)
from tests.conftest import write_reach_dataset
from tests.test_feature_cache import CAMERA, cache_policy, cache_root  # noqa: F401 (cache_root: the module's cache)

CAMERA_FILE = f"{CAMERA}.safetensors"


@pytest.fixture
def cache(cache_root, tmp_path) -> Path:
    """A copy of the module's cache whose files are hard links to it: tests replace a file, never write into one."""
    copy = tmp_path / "cache"
    shutil.copytree(cache_root, copy, copy_function=os.link)
    return copy


def replace(path: Path, data: bytes) -> None:
    """New bytes at ``path``, leaving the file it was a hard link to unchanged."""
    path.unlink()
    path.write_bytes(data)


def refused(cache: Path, name: str, problem: str, manifest: CacheManifest | None) -> None:
    """Opening the cache fails with ``<path of name> <problem>`` and ends with the rebuild command (from the manifest,
    or with placeholders when the manifest is the damaged file)."""
    path = cache / CACHE_DIR / name
    with pytest.raises(ValueError, match=re.escape(f"{path} ") + problem) as caught:
        cache_policy(cache)
    assert str(caught.value).endswith(f"Rebuild the cache: {rebuild_command(cache, manifest)}")


def manifest_of(cache: Path) -> CacheManifest:
    return CacheManifest.read(cache / CACHE_DIR / MANIFEST_FILE)


def torch_saved(data: bytes) -> bytes:
    """The same tensors written with torch.save (a pickle), as a script that skips safetensors would."""
    buffer = io.BytesIO()
    torch.save(load(data), buffer)
    return buffer.getvalue()


# --- Files that are not readable safetensors -----------------------------------------------------------------

BYTE_DAMAGE = {  # the patterns of tests/test_checkpoint_safety.py, plus a pickle in place of safetensors
    "empty": lambda data: b"",
    "in-length": lambda data: data[:4],  # cut inside the 8-byte header length
    "in-header": lambda data: data[: 8 + int.from_bytes(data[:8], "little") // 2],  # cut inside the JSON header
    "in-tensors": lambda data: data[: len(data) // 2],  # cut inside the tensors (a full disk, a killed copy)
    "one-short": lambda data: data[:-1],
    "one-extra": lambda data: data + b"\0",
    "header-byte": lambda data: data[:18] + b"\xff" + data[19:],  # a header byte that is not UTF-8
    "garbage": lambda data: data[::-1],
    "torch-save": torch_saved,
}


@pytest.mark.parametrize("name", [CAMERA_FILE, BACKBONE_FILE])
@pytest.mark.parametrize("damage", BYTE_DAMAGE.values(), ids=BYTE_DAMAGE.keys())
def test_an_unreadable_cache_file_names_itself_and_the_rebuild(cache, name, damage):
    path = cache / CACHE_DIR / name
    replace(path, damage(path.read_bytes()))
    refused(cache, name, "is not a readable safetensors file .*: it is truncated or corrupted", manifest_of(cache))


@pytest.mark.parametrize("name", [CAMERA_FILE, BACKBONE_FILE, MANIFEST_FILE])
def test_a_missing_cache_file_names_itself_and_the_rebuild(cache, name):
    manifest = manifest_of(cache) if name != MANIFEST_FILE else None
    (cache / CACHE_DIR / name).unlink()
    refused(cache, name, "is missing", manifest)


# --- Camera features of the wrong dtype or shape, or not finite ----------------------------------------------

ROWS = ("F16", (14, 1, 512))  # (dtype, shape) of the cached features: 14 frames, M = 1, d_f = 512


@pytest.mark.parametrize(
    ("edit", "found"),
    [
        (lambda f: {"features": f.float()}, {"features": ("F32", (14, 1, 512))}),
        (lambda f: {"features": f[:13]}, {"features": ("F16", (13, 1, 512))}),  # fewer rows than the dataset's frames
        (lambda f: {"features": torch.cat([f, f[:1]])}, {"features": ("F16", (15, 1, 512))}),
        (lambda f: {"features": f[..., :256].contiguous()}, {"features": ("F16", (14, 1, 256))}),  # not resnet18's d_f
        (lambda f: {"features": torch.cat([f, f], 1)}, {"features": ("F16", (14, 2, 512))}),  # not its M at 32x32
        (lambda f: {"rows": f}, {"rows": ROWS}),
        (lambda f: {"features": f, "index": torch.arange(14)}, {"features": ROWS, "index": ("I64", (14,))}),
    ],
    ids=["float32", "rows-short", "rows-extra", "feature-size", "locations", "renamed", "extra-tensor"],
)
def test_camera_features_of_another_dtype_or_shape_are_refused(cache, edit, found):
    path = cache / CACHE_DIR / CAMERA_FILE
    replace(path, save(edit(load_file(path)["features"])))
    problem = f"holds {found} (name: (dtype, shape)); expected {({'features': ROWS})}"
    refused(cache, CAMERA_FILE, re.escape(problem), manifest_of(cache))


@pytest.mark.parametrize("value", [float("nan"), float("inf")], ids=["nan", "inf"])
def test_camera_features_that_are_not_finite_are_refused(cache, value):
    path = cache / CACHE_DIR / CAMERA_FILE
    features = load_file(path)["features"]
    features[3, 0, 7] = value
    replace(path, save({"features": features}))
    where = "not finite at 1 of 512 (location, channel) entries, the first (0, 7)"
    refused(cache, CAMERA_FILE, f"holds NaN or inf features: .* {re.escape(where)}", manifest_of(cache))


# --- A backbone file that is not the trunk's -----------------------------------------------------------------


def set_first(state: dict, name: str, value: float) -> dict:
    state[name].view(-1)[0] = value
    return state


CONV1 = (64, 3, 7, 7)  # the shape of the trunk's first convolution, "0.weight"


@pytest.mark.parametrize(
    ("edit", "problem"),
    [
        (lambda s: {k: v for k, v in s.items() if k != "0.weight"}, "missing=['0.weight'] unexpected=[] wrong"),
        (lambda s: {**s, "fc.weight": torch.zeros(2, 512)}, "missing=[] unexpected=['fc.weight'] wrong"),
        (
            lambda s: {**s, "0.weight": torch.zeros(64, 3, 3, 3)},
            f"=[('0.weight', (torch.float32, (64, 3, 3, 3)), (torch.float32, {CONV1}))]",
        ),
        (
            lambda s: {k: v.half() if v.is_floating_point() else v for k, v in s.items()},
            f"=[('0.weight', (torch.float16, {CONV1}), (torch.float32, {CONV1})), ",
        ),
        (lambda s: set_first(s, "0.weight", float("nan")), "holds NaN or inf values in ['0.weight']"),
        (lambda s: set_first(s, "1.running_var", float("inf")), "holds NaN or inf values in ['1.running_var']"),
    ],
    ids=["tensor-missing", "tensor-extra", "shape", "dtype", "nan", "inf"],
)
def test_a_backbone_file_that_is_not_the_trunk_is_refused(cache, edit, problem):
    path = cache / CACHE_DIR / BACKBONE_FILE
    replace(path, save(edit(load_file(path))))
    refused(cache, BACKBONE_FILE, f".*{re.escape(problem)}", manifest_of(cache))


# --- A manifest that does not parse or does not hold this version's fields ------------------------------------


def edited(edit):
    """A damage pattern that edits the parsed manifest and writes it back as JSON."""
    def damage(data: bytes) -> bytes:
        manifest = json.loads(data)
        edit(manifest)
        return json.dumps(manifest).encode()
    return damage


FIELDS = "does not have the fields of this version's manifest"
WRONG = "has values of the wrong type:"


@pytest.mark.parametrize(
    ("damage", "problem"),
    [
        (lambda data: b"", "does not parse as JSON (Expecting value"),
        (lambda data: data[: len(data) // 2], "does not parse as JSON ("),  # cut short
        (lambda data: data[:20] + b"\xff" + data[21:], "does not parse as JSON ('utf-8' codec can't decode byte 0xff"),
        (lambda data: json.dumps([json.loads(data)]).encode(), "holds a JSON list, not an object"),
        (edited(lambda m: m.pop("feature_shape")), f"{FIELDS} (missing: ['feature_shape'], unknown: [])"),
        (  # a manifest written before the fingerprint and the rebuild settings were recorded
            edited(lambda m: [m.pop(k) for k in ("seed", "source_root", "source_fingerprint")]),
            f"{FIELDS} (missing: ['seed', 'source_root', 'source_fingerprint'], unknown: []): it was written by "
            f"lerobot_policy_chronos {version('lerobot_policy_chronos')} in another format, or edited",
        ),
        (edited(lambda m: m.update(compression="zstd")), f"{FIELDS} (missing: [], unknown: ['compression'])"),
        (edited(lambda m: m.update(total_frames="14")), f"{WRONG} total_frames='14' (expected int)"),
        (edited(lambda m: m.update(seed=True)), f"{WRONG} seed=True (expected int)"),
        (edited(lambda m: m.update(feature_shape=[512])), f"{WRONG} feature_shape=[512] (expected tuple[int, int])"),
        (
            edited(lambda m: m.update(cameras={CAMERA: [3, 32]})),
            f"{WRONG} cameras={{'{CAMERA}': [3, 32]}} (expected dict[str, tuple[int, int, int]])",
        ),
        (
            edited(lambda m: m.update(backbone="resnet50")),
            "names the backbone 'resnet50'; this version knows ['dinov2_vits14', 'resnet18']",
        ),
        (
            edited(lambda m: m.update(feature_shape=[1, 384])),
            "gives feature_shape [1, 384], but resnet18 at image size [32, 32] computes (M, d_f) = [1, 512]",
        ),
    ],
    ids=["empty", "cut", "not-utf8", "list", "field-missing", "older-format", "field-unknown", "str-for-int",
         "bool-for-int", "shape-length", "camera-shape", "backbone-unknown", "feature-shape"],
)
def test_a_damaged_manifest_names_itself_and_the_rebuild(cache, damage, problem):
    path = cache / CACHE_DIR / MANIFEST_FILE
    replace(path, damage(path.read_bytes()))
    refused(cache, MANIFEST_FILE, re.escape(problem), None)


# --- The fix, and the write side -----------------------------------------------------------------------------


def test_the_rebuild_command_of_a_refusal_rebuilds_the_cache(cache, cache_root, reach_image_dataset_root):
    """A camera file cut short (a full disk, an interrupted copy): the refusal's command, run, writes the cache as it
    was built."""
    path = cache / CACHE_DIR / CAMERA_FILE
    replace(path, path.read_bytes()[:-100])
    with pytest.raises(ValueError, match="Rebuild the cache: ") as caught:
        cache_policy(cache)
    command = shlex.split(str(caught.value).split("Rebuild the cache: ")[1])
    assert command == [
        CACHE_COMMAND, "--repo-id", "local/reach", "--root", str(reach_image_dataset_root), "--backbone", "resnet18",
        "--image-size", "32", "32", "--pretrained-backbone-weights", "null", "--seed", "0", "--output-root", str(cache),
        "--overwrite",
    ]
    assert rebuild_command(cache) == (  # without a readable manifest
        f"{CACHE_COMMAND} --repo-id <source repo id> --root <source dataset root> --output-root {cache} --overwrite"
    )
    assert main([*command[1:], "--num-workers", "0"]) == 0
    cache_policy(cache)
    for name in (CAMERA_FILE, BACKBONE_FILE):
        for key, value in load_file(cache_root / CACHE_DIR / name).items():
            torch.testing.assert_close(load_file(cache / CACHE_DIR / name)[key], value, rtol=0, atol=0, msg=key)
    assert manifest_of(cache) == manifest_of(cache_root)


def fingerprint(root: Path) -> str:
    return source_fingerprint(LeRobotDatasetMetadata("local/reach", root=root))


def test_the_fingerprint_is_of_the_source_data_wherever_it_lies(cache_root, reach_image_dataset_root, tmp_path):
    built = fingerprint(reach_image_dataset_root)
    assert manifest_of(cache_root).source_fingerprint == built and len(built) == 64
    moved = tmp_path / "moved"
    shutil.copytree(reach_image_dataset_root, moved)
    assert fingerprint(moved) == built
    write_reach_dataset(tmp_path / "rerecorded", lengths=[6, 8], with_image=True, seed=1)  # same layout, other frames
    assert fingerprint(tmp_path / "rerecorded") != built
    (data_file,) = (moved / "data").rglob("*.parquet")
    data_file.write_bytes(data_file.read_bytes() + b"\0")
    assert fingerprint(moved) != built


def test_the_cache_command_replaces_an_existing_cache_only_when_told(cache, reach_image_dataset_root, tmp_path, capsys):
    other = tmp_path / "other"
    write_reach_dataset(other, lengths=[5, 7], with_image=True, seed=1)
    ours, theirs = (fingerprint(root) for root in (reach_image_dataset_root, other))
    manifest_path = cache / CACHE_DIR / MANIFEST_FILE
    before = manifest_path.read_bytes()
    args = ["--repo-id", "local/reach", "--image-size", "32", "32", "--pretrained-backbone-weights", "null",
            "--num-workers", "0", "--output-root", str(cache)]

    assert main([*args, "--root", str(reach_image_dataset_root)]) == 1
    assert f"already exists: a feature cache of this dataset, local/reach at {reach_image_dataset_root} (14 frames, " \
           f"fingerprint {ours[:12]}). Pass --overwrite to rebuild it" in capsys.readouterr().err
    assert main([*args, "--root", str(other)]) == 1
    assert (
        f"already exists: a feature cache built from another source, local/reach at {reach_image_dataset_root} (14 "
        f"frames, fingerprint {ours[:12]}), not local/reach at {other} (12 frames, fingerprint {theirs[:12]}). Choose "
        "another --output-root, or pass --overwrite to replace it."
    ) in capsys.readouterr().err
    assert manifest_path.read_bytes() == before

    assert main([*args, "--root", str(other), "--overwrite"]) == 0
    rebuilt = manifest_of(cache)
    assert (rebuilt.source_fingerprint, rebuilt.source_root, rebuilt.total_frames) == (theirs, str(other), 12)

    replace(manifest_path, b"")
    assert main([*args, "--root", str(other)]) == 1
    unknown = f"a feature cache whose {MANIFEST_FILE} cannot be read, so what it was built from is unknown"
    assert unknown in capsys.readouterr().err
    (tmp_path / "folder").mkdir()
    assert main([*args[:-1], str(tmp_path / "folder"), "--root", str(other)]) == 1
    assert "already exists and is not a feature cache" in capsys.readouterr().err

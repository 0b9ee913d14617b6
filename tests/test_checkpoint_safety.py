"""Loading a checkpoint: corrupted weights, configs of other versions or policies and processor files of another
checkpoint fail with a message naming the file and the fix; a Hub revision pins its own weights (offline, from a
local Hub cache); and nothing in a checkpoint folder is executed (a payload that writes a marker file when run
stays unrun, while the same payload run by pickle or by LeRobot's processor loader writes it)."""

import hashlib
import json
import pickle
from pathlib import Path

import huggingface_hub
import pytest
import torch
from draccus.utils import DecodingError
from lerobot.configs import NormalizationMode, PreTrainedConfig
from lerobot.configs.types import FeatureType, PolicyFeature
from lerobot.policies.act.configuration_act import ACTConfig
from lerobot.processor import PolicyProcessorPipeline
from lerobot.utils.constants import ACTION, OBS_ENV_STATE, OBS_STATE
from safetensors.torch import load_file, save_file

from lerobot_chronos.configuration_chronos import ChronosConfig
from lerobot_chronos.modeling_chronos import ChronosPolicy
from lerobot_chronos.processor_chronos import make_chronos_pre_post_processors
from tests.conftest import TINY

PREPROCESSOR, POSTPROCESSOR = "policy_preprocessor.json", "policy_postprocessor.json"
NORMALIZER_STATS = "policy_preprocessor_step_3_normalizer_processor.safetensors"


def chronos_config(state_dim: int = 3, **overrides) -> ChronosConfig:
    return ChronosConfig(
        **{**TINY, **overrides},
        input_features={
            OBS_STATE: PolicyFeature(FeatureType.STATE, (state_dim,)),
            OBS_ENV_STATE: PolicyFeature(FeatureType.ENV, (2,)),
        },
        output_features={ACTION: PolicyFeature(FeatureType.ACTION, (3,))},
    )


def statistics(config: ChronosConfig) -> dict[str, dict[str, torch.Tensor]]:
    features = {**config.input_features, **config.output_features}
    return {k: {"mean": torch.zeros(f.shape), "std": torch.ones(f.shape)} for k, f in features.items()}


def save_processors(config: ChronosConfig, folder: Path, stats: dict | None = None) -> None:
    for pipeline in make_chronos_pre_post_processors(config, statistics(config) if stats is None else stats):
        pipeline.save_pretrained(folder)


def save_checkpoint(folder: Path, seed: int = 0) -> ChronosPolicy:
    """A state-only Chronos checkpoint as lerobot-train writes it: config.json, model.safetensors, processors."""
    torch.manual_seed(seed)
    policy = ChronosPolicy(chronos_config())
    policy.save_pretrained(folder)
    save_processors(policy.config, folder)
    return policy


def assert_weights_equal(policy: ChronosPolicy, weights: dict[str, torch.Tensor]) -> None:
    state = policy.state_dict()
    assert state.keys() == weights.keys()
    for name, value in weights.items():
        torch.testing.assert_close(state[name], value, rtol=0, atol=0, msg=name)


def test_a_checkpoint_with_its_own_processors_loads(tmp_path):
    saved = save_checkpoint(tmp_path)
    assert_weights_equal(ChronosPolicy.from_pretrained(tmp_path), saved.state_dict())


# --- Corrupted weights ---------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "damage",
    [
        lambda data: b"",  # empty
        lambda data: data[:4],  # cut inside the 8-byte header length
        lambda data: data[: 8 + int.from_bytes(data[:8], "little") // 2],  # cut inside the JSON header
        lambda data: data[: len(data) // 2],  # cut inside the tensors
        lambda data: data[:-1],  # one byte short
        lambda data: data + b"\0",  # one byte too many
        lambda data: data[:18] + b"\xff" + data[19:],  # a header byte that is not UTF-8
        lambda data: bytes(reversed(data)),  # garbage
    ],
    ids=["empty", "in-length", "in-header", "in-tensors", "one-short", "one-extra", "header-byte", "garbage"],
)
def test_a_damaged_weights_file_names_itself_and_the_fix(tmp_path, damage):
    save_checkpoint(tmp_path)
    weights = tmp_path / "model.safetensors"
    weights.write_bytes(damage(weights.read_bytes()))
    with pytest.raises(ValueError, match="model.safetensors is not a readable safetensors file") as caught:
        ChronosPolicy.from_pretrained(tmp_path)
    assert str(weights) in str(caught.value) and "Download it again" in str(caught.value)


# --- Configs of another version or policy --------------------------------------------------------------------


def edit_config(folder: Path, edit) -> None:
    path = folder / "config.json"
    config = json.loads(path.read_text())
    edit(config)
    path.write_text(json.dumps(config))


def test_a_config_field_this_version_does_not_know_is_named(tmp_path):
    save_checkpoint(tmp_path)
    edit_config(tmp_path, lambda c: c.update(ssm_kernel="fused"))  # as a later version might add
    with pytest.raises(ValueError, match="`ssm_kernel` are not valid for ChronosConfig") as caught:
        ChronosPolicy.from_pretrained(tmp_path)
    assert "lerobot_policy_chronos 0." in str(caught.value) and "install the version that wrote" in str(caught.value)
    # lerobot-eval's --policy.path parses with LeRobot's PreTrainedConfig: draccus names the field there too.
    with pytest.raises(DecodingError, match="`ssm_kernel` are not valid for ChronosConfig"):
        PreTrainedConfig.from_pretrained(tmp_path)


def test_a_config_value_of_the_wrong_type_is_named(tmp_path):
    save_checkpoint(tmp_path)
    edit_config(tmp_path, lambda c: c.update(chunk_size="sixteen"))
    with pytest.raises(ValueError, match="chunk_size"):
        ChronosPolicy.from_pretrained(tmp_path)


def test_a_config_older_than_a_field_takes_its_default(tmp_path):
    save_checkpoint(tmp_path)
    edit_config(tmp_path, lambda c: c.pop("markovian"))
    assert ChronosPolicy.from_pretrained(tmp_path).config.markovian is ChronosConfig.markovian


def test_the_config_of_another_policy_is_refused(tmp_path):
    chronos = chronos_config()
    ACTConfig(input_features=chronos.input_features, output_features=chronos.output_features)._save_pretrained(tmp_path)
    with pytest.raises(ValueError, match="is a `act` policy, not `chronos`"):
        ChronosPolicy.from_pretrained(tmp_path)


# --- Processor files of another checkpoint -------------------------------------------------------------------


def processors_of_a_14_dim_state(folder: Path) -> None:
    save_processors(chronos_config(state_dim=14), folder)


def processors_without_environment_statistics(folder: Path) -> None:
    config = chronos_config()
    save_processors(config, folder, {k: v for k, v in statistics(config).items() if k != OBS_ENV_STATE})


def processors_with_statistics_of_another_shape(folder: Path) -> None:
    stats = load_file(folder / NORMALIZER_STATS)
    save_file({**stats, f"{OBS_STATE}.mean": torch.zeros(4), f"{OBS_STATE}.std": torch.ones(4)}, folder / NORMALIZER_STATS)


def processors_with_other_modes(folder: Path) -> None:
    config = chronos_config()
    config.normalization_mapping = {**config.normalization_mapping, "STATE": NormalizationMode.MIN_MAX}
    save_processors(config, folder)


def processors_without_normalizer(folder: Path) -> None:
    path = folder / PREPROCESSOR
    saved = json.loads(path.read_text())
    saved["steps"] = [s for s in saved["steps"] if s["registry_name"] != "normalizer_processor"]
    path.write_text(json.dumps(saved))


@pytest.mark.parametrize(
    ("replace", "message"),
    [
        (processors_of_a_14_dim_state, "`observation.state`: .*'shape': \\[14\\]} in policy_preprocessor.json, .*\\[3\\]"),
        (processors_without_environment_statistics, "do not fit `observation.environment_state` of shape \\(2,\\): .*none saved"),
        (processors_with_statistics_of_another_shape, "do not fit `observation.state` of shape \\(3,\\)"),
        (processors_with_other_modes, "normalises with .*'STATE': 'MIN_MAX'"),
        (processors_without_normalizer, "policy_preprocessor.json has no `NormalizerProcessorStep` step"),
    ],
    ids=["features", "missing-statistics", "statistics-shape", "modes", "no-normalizer"],
)
def test_processor_files_of_another_checkpoint_are_refused(tmp_path, replace, message):
    """Without the check LeRobot loads each of these: the first fails at the first observation with a broadcasting
    error, the second and fifth pass features through un-normalised, the fourth normalises them differently."""
    save_checkpoint(tmp_path)
    replace(tmp_path)
    with pytest.raises(ValueError, match=message) as caught:
        ChronosPolicy.from_pretrained(tmp_path)
    assert "save them again with this config's pipeline" in str(caught.value)


def test_a_normaliser_listing_features_it_passes_through_loads(tmp_path):
    """lerobot-train --resume (or --policy.path) saves the normaliser with every input feature, the camera image
    too (VISUAL: IDENTITY), which this package's pipeline leaves out: that checkpoint loads. A listed feature the
    step would normalise (a mode with statistics saved) is still refused."""
    saved = save_checkpoint(tmp_path)
    path = tmp_path / PREPROCESSOR
    pipeline = json.loads(path.read_text())
    normaliser = next(s for s in pipeline["steps"] if s["registry_name"] == "normalizer_processor")
    normaliser["config"]["features"]["observation.images.top"] = {"type": "VISUAL", "shape": [3, 24, 32]}
    path.write_text(json.dumps(pipeline))
    assert_weights_equal(ChronosPolicy.from_pretrained(tmp_path), saved.state_dict())
    normaliser["config"]["features"]["observation.other"] = {"type": "STATE", "shape": [2]}
    path.write_text(json.dumps(pipeline))
    assert_weights_equal(ChronosPolicy.from_pretrained(tmp_path), saved.state_dict())  # no statistics: passed through
    stats = load_file(tmp_path / NORMALIZER_STATS)
    save_file({**stats, "observation.other.mean": torch.zeros(2), "observation.other.std": torch.ones(2)},
              tmp_path / NORMALIZER_STATS)
    with pytest.raises(ValueError, match="`observation.other`: .*STATE.* in policy_preprocessor.json, None in config.json"):
        ChronosPolicy.from_pretrained(tmp_path)


# --- A pinned Hub revision, offline ----------------------------------------------------------------------------


def test_a_pinned_revision_loads_its_own_weights_from_the_hub_cache(tmp_path):
    """The Hub cache layout (models--org--name/snapshots/<commit>/, refs/main) with two commits of one repository."""
    assert huggingface_hub.constants.HF_HUB_OFFLINE  # conftest: nothing here may reach the network
    cache = tmp_path / "hub"
    repo = cache / "models--org--chronos"
    first, second = (hashlib.sha1(name).hexdigest() for name in (b"first", b"second"))
    weights = {}
    for seed, commit in enumerate((first, second)):
        save_checkpoint(repo / "snapshots" / commit, seed=seed)
        weights[commit] = load_file(repo / "snapshots" / commit / "model.safetensors")
    (repo / "refs").mkdir()
    (repo / "refs" / "main").write_text(second)
    assert not torch.equal(weights[first]["model.condition.proj.weight"], weights[second]["model.condition.proj.weight"])

    for revision, commit in [(first, first), (second, second), (None, second), ("main", second)]:
        policy = ChronosPolicy.from_pretrained("org/chronos", revision=revision, cache_dir=cache)
        assert_weights_equal(policy, weights[commit])
    with pytest.raises(FileNotFoundError):  # a revision the cache does not hold
        ChronosPolicy.from_pretrained("org/chronos", revision=hashlib.sha1(b"third").hexdigest(), cache_dir=cache)


# --- Nothing in a checkpoint runs ---------------------------------------------------------------------------


class WritesMarker:
    """Unpickling this object calls open(marker, "w"): the marker file exists if and only if the code ran."""

    def __init__(self, marker: Path):
        self.marker = marker

    def __reduce__(self):
        return open, (str(self.marker), "w")


def test_pickle_files_in_a_checkpoint_are_never_opened(tmp_path):
    marker = tmp_path / "code-ran"
    payload = pickle.dumps(WritesMarker(marker))
    pickle.loads(payload)  # the payload is live ...
    assert marker.exists()
    marker.unlink()

    checkpoint = tmp_path / "checkpoint"
    saved = save_checkpoint(checkpoint)
    for name in ("pytorch_model.bin", "model.pt", "model.pkl", "training_state.pt"):
        (checkpoint / name).write_bytes(payload)
    assert_weights_equal(ChronosPolicy.from_pretrained(checkpoint), saved.state_dict())  # ... and never run here
    (checkpoint / "model.safetensors").unlink()
    with pytest.raises(FileNotFoundError, match="model.safetensors"):  # no fallback to the pickle
        ChronosPolicy.from_pretrained(checkpoint)
    assert not marker.exists()


def test_a_config_naming_code_is_refused_unrun(tmp_path):
    marker = tmp_path / "code-ran"
    save_checkpoint(tmp_path / "checkpoint")
    edit_config(tmp_path / "checkpoint", lambda c: c.update(_target_="builtins.open", file=str(marker), mode="w"))
    with pytest.raises(ValueError, match="`_target_`"):
        ChronosPolicy.from_pretrained(tmp_path / "checkpoint")
    assert not marker.exists()


def test_a_processor_step_named_by_import_path_is_refused_unrun(tmp_path):
    """LeRobot's processor loader imports a step's ``class`` and calls it with the file's config; lerobot-eval loads
    the policy before the processors, so the policy's check stops such a file first."""
    marker = tmp_path / "code-ran"
    checkpoint = tmp_path / "checkpoint"
    save_checkpoint(checkpoint)
    path = checkpoint / PREPROCESSOR
    saved = json.loads(path.read_text())
    saved["steps"].insert(0, {"class": "builtins.open", "config": {"file": str(marker), "mode": "w"}})
    path.write_text(json.dumps(saved))

    with pytest.raises(ValueError, match="by import path \\(\\['builtins.open'\\]\\)"):
        ChronosPolicy.from_pretrained(checkpoint)
    assert not marker.exists()
    with pytest.raises(TypeError):  # the payload is live: LeRobot's own loader runs it, then notices
        PolicyProcessorPipeline.from_pretrained(checkpoint, PREPROCESSOR)
    assert marker.exists()

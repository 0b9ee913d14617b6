"""Pre/post-processing of Chronos: LeRobot's default pipeline (rename, batch, device, normalise; unnormalise,
to cpu), with point clouds left in metric units (per-element statistics of an unordered point set mean
nothing, and the PointNet encoder is permutation-invariant) and camera images left in [0, 1] (the frozen
backbone normalises them itself, identically in the feature cache and at deployment).

The dataset's standard deviations are floored at ``STD_FLOOR`` before they reach the (un)normaliser: a feature
that barely moves over the whole dataset (the joints of an arm that stays home) would otherwise be divided by
its jitter, or by LeRobot's epsilon of 1e-8 where the aggregated std comes out as 0 with a mean a few 1e-6 off,
and become an input or a target in the hundreds of thousands that drowns every other feature.

``check_saved_processors`` holds a checkpoint's saved pipelines against its config before LeRobot loads them."""

import json
from collections.abc import Callable
from pathlib import Path
from typing import Any

import torch
from lerobot.configs.types import FeatureType, NormalizationMode
from lerobot.processor import (
    NormalizerProcessorStep,
    PolicyAction,
    PolicyProcessorPipeline,
    ProcessorStepRegistry,
    UnnormalizerProcessorStep,
    make_default_policy_processor_steps,
    make_policy_processor_pipelines,
)
from safetensors import SafetensorError, safe_open

from lerobot_chronos.configuration_chronos import OBS_POINT_CLOUD, ChronosConfig

# Floor of every feature's std in the (un)normalisation statistics, in the feature's own units (1e-3 rad of a
# joint, 1 mm of a position): below it a feature is jitter, not signal, and is left unscaled rather than amplified.
STD_FLOOR = 1e-3

# The statistics each normalisation mode reads, as LeRobot's normalize_processor does.
MODE_STATISTICS = {
    NormalizationMode.MEAN_STD: ("mean", "std"),
    NormalizationMode.MIN_MAX: ("min", "max"),
    NormalizationMode.QUANTILES: ("q01", "q99"),
    NormalizationMode.QUANTILE10: ("q10", "q90"),
}


def make_chronos_pre_post_processors(
    config: ChronosConfig,
    dataset_stats: dict[str, dict[str, torch.Tensor]] | None = None,
) -> tuple[
    PolicyProcessorPipeline[dict[str, Any], dict[str, Any]],
    PolicyProcessorPipeline[PolicyAction, PolicyAction],
]:
    dataset_stats = floor_std(dataset_stats)
    steps = make_default_policy_processor_steps(config, dataset_stats)
    normalized = {
        k: f
        for k, f in {**config.input_features, **config.output_features}.items()
        if k != OBS_POINT_CLOUD and f.type is not FeatureType.VISUAL
    }
    normalize = NormalizerProcessorStep(features=normalized, norm_map=config.normalization_mapping, stats=dataset_stats)
    return make_policy_processor_pipelines(
        input_steps=[steps.rename_observations, steps.add_batch_dim, steps.to_device, normalize],
        output_steps=[steps.unnormalize, steps.to_cpu],
    )


def floor_std(stats: dict[str, dict[str, Any]] | None) -> dict[str, dict[str, Any]] | None:
    """``stats`` with every feature's "std" raised to at least ``STD_FLOOR`` (a new dict; the others unchanged)."""
    if stats is None:
        return None
    return {
        key: {**entry, "std": torch.as_tensor(entry["std"], dtype=torch.float32).clamp_min(STD_FLOOR)}
        if "std" in entry else entry
        for key, entry in stats.items()
    }


def check_saved_processors(config: ChronosConfig, checkpoint_file: Callable[[str], Path | None]) -> None:
    """Refuse saved processor pipelines that do not belong to ``config``, naming the file, the feature and the fix.

    ``checkpoint_file(name)`` gives the checkpoint's file ``name``, or None where it has none (a checkpoint saved
    without processors is not checked). The files are read as data (JSON and safetensors), never executed:

    - every step must be named by LeRobot's registry: a step named by import path (``"class"``) would make
      LeRobot's loader import that module and call it with the file's arguments;
    - each (un)normalisation step must have the features and modes this config's pipeline has, and the statistics
      its mode reads (``MODE_STATISTICS``) at each feature's shape. Otherwise LeRobot loads the files and fails at
      the first observation with a broadcasting error, or, for a feature without statistics, passes it through
      un-normalised.
    """
    for expected in make_chronos_pre_post_processors(config):
        path = checkpoint_file(f"{expected.name}.json")
        if path is None:
            continue
        saved = json.loads(path.read_text())
        by_import_path = [entry["class"] for entry in saved["steps"] if "registry_name" not in entry]
        if by_import_path:
            raise ValueError(
                f"{path.name} names processor steps by import path ({by_import_path}); loading them would import and "
                "call that code. A Chronos checkpoint's processors are LeRobot's registered steps: save them again with "
                "make_chronos_pre_post_processors, or use processors from a source you trust."
            )
        saved_steps = {ProcessorStepRegistry.get(entry["registry_name"]): entry for entry in saved["steps"]}
        for step in expected.steps:
            if isinstance(step, NormalizerProcessorStep | UnnormalizerProcessorStep):
                _check_normalisation_step(path, step, saved_steps.get(type(step)), checkpoint_file)


def passes_through(key: str, feature: dict, modes: dict[str, str], shapes: dict[str, tuple]) -> bool:
    """Whether a saved (un)normalisation step leaves feature ``key`` as it is: its type's mode is IDENTITY, or no
    statistic of it is saved (LeRobot's step passes both through). lerobot-train lists every input feature in the
    normaliser of a run it continues (``--resume``, or ``--policy.path``), the camera images too, which this
    package's pipeline leaves out; such an entry changes nothing."""
    if not isinstance(feature, dict):
        return False
    mode = modes.get(feature.get("type"), NormalizationMode.IDENTITY.value)
    return mode == NormalizationMode.IDENTITY.value or not any(stat.startswith(f"{key}.") for stat in shapes)


def _check_normalisation_step(
    path: Path,
    step: NormalizerProcessorStep | UnnormalizerProcessorStep,
    entry: dict | None,
    checkpoint_file: Callable[[str], Path | None],
) -> None:
    """``step`` as this config's pipeline makes it against ``entry``, its saved form in the file ``path``."""
    fix = "The processor files come from another checkpoint or dataset: save them again with this config's pipeline."
    name = type(step).__name__
    if entry is None:
        raise ValueError(f"{path.name} has no `{name}` step; config.json's features need one. {fix}")
    stats_file = checkpoint_file(entry["state_file"]) if "state_file" in entry else None
    shapes = {}
    if stats_file is not None:
        try:
            with safe_open(stats_file, "pt") as stats:
                shapes = {key: tuple(stats.get_slice(key).get_shape()) for key in stats.keys()}
        except SafetensorError as error:
            raise ValueError(f"{stats_file} is not a readable safetensors file ({error}). {fix}") from error
    expected = {key: {"type": f.type.value, "shape": list(f.shape)} for key, f in step.features.items()}
    modes = {t.value: m.value for t, m in step.norm_map.items()}
    saved = {
        key: feature
        for key, feature in entry.get("config", {}).get("features", {}).items()
        if key in expected or not passes_through(key, feature, modes, shapes)
    }
    differing = sorted(key for key in expected.keys() | saved.keys() if expected.get(key) != saved.get(key))
    if differing:
        pairs = "; ".join(f"`{k}`: {saved.get(k)} in {path.name}, {expected.get(k)} in config.json" for k in differing)
        raise ValueError(f"The `{name}` step of {path.name} does not match config.json: {pairs}. {fix}")
    if entry["config"].get("norm_map") != modes:
        raise ValueError(
            f"The `{name}` step of {path.name} normalises with {entry['config'].get('norm_map')}; config.json's "
            f"normalization_mapping is {modes}. {fix}"
        )
    for key, feature in step.features.items():
        needed = [f"{key}.{stat}" for stat in MODE_STATISTICS.get(step.norm_map.get(feature.type), ())]
        if any(shapes.get(stat) != tuple(feature.shape) for stat in needed):
            found = {stat: shapes.get(stat, "none saved") for stat in needed}
            raise ValueError(
                f"The statistics of the `{name}` step of {path.name} do not fit `{key}` of shape "
                f"{tuple(feature.shape)}: {found}. {fix}"
            )

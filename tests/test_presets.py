"""CPU_PRESET sets ChronosConfig fields to a valid, smaller model and reaches lerobot-train as policy flags; so
do the ablations of ALOHA_ABLATIONS."""

from dataclasses import fields
from pathlib import Path

import draccus

from lerobot_chronos.configuration_chronos import ChronosConfig
from lerobot_chronos.pipeline import train_command
from lerobot_chronos.presets import ALOHA_ABLATIONS, CPU_PRESET


def test_the_cpu_preset_sets_chronos_config_fields_to_a_valid_smaller_model():
    assert set(CPU_PRESET) <= {f.name for f in fields(ChronosConfig)}
    config, paper = ChronosConfig(**CPU_PRESET), ChronosConfig()
    assert config.token_dim < paper.token_dim and config.ssm_layers < paper.ssm_layers


def test_the_preset_reaches_lerobot_train_as_policy_flags():
    command = train_command("chronos", CPU_PRESET, "local/x", Path("data"), Path("out"), steps=10, batch_size=2)
    assert all(f"--policy.{name}={value}" in command for name, value in CPU_PRESET.items())


def test_each_ablation_parses_from_the_flags_lerobot_train_gets():
    """The flags train_command writes for each row of the paper's ablation table, read by draccus as
    lerobot-train reads --policy.* flags, give that row's config."""
    for overrides in ALOHA_ABLATIONS.values():
        command = train_command("chronos", overrides, "local/x", Path("data"), Path("out"), steps=10, batch_size=2)
        flags = [f for f in command if f.startswith("--policy.") and f[9:].split("=")[0] in overrides]
        config = draccus.parse(ChronosConfig, args=[f.replace("--policy.", "--", 1) for f in flags])
        assert {k: getattr(config, k) for k in overrides} == overrides

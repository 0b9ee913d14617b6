"""Named ChronosConfig presets.

``ChronosConfig``'s defaults are the paper's 0.3B-parameter GPU model. ``CPU_PRESET`` is the CPU-sized
Chronos that the main job (``scripts/demo.py``), the benchmarks and README.md use: field name -> value,
given to Python as ``ChronosConfig(**CPU_PRESET, ...)`` and to ``lerobot-train`` as one ``--policy.<field>=<value>``
flag per entry. This module imports nothing, so the policy side can read it without the simulator.
"""

CPU_PRESET = {
    "token_dim": 128,
    "proprio_dim": 64,
    "ssm_layers": 2,
    "ssm_state_dim": 32,
    "ssm_head_dim": 32,
    "condition_dim": 128,
    "generator_dim": 256,
    "generator_blocks": 2,
    "bridge_hidden_dim": 256,
    "optimizer_lr": 1e-3,
    "scheduler_warmup_steps": 50,
    "max_episode_length": 400,
}


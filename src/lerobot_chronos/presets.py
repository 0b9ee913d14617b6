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


# The ablations of the paper's ALOHA insertion table (tab. aloha_ablation), each as the ChronosConfig fields it sets
# over the full model's (IMLE prior + second-order bridge with the quartic schedule, 90% in the paper); the mapping
# is explained in ChronosConfig's docstring and docs/method.md, "Ablations". Key: the paper's row and success.
ALOHA_ABLATIONS = {
    "regression": {"action_generator": "regression", "use_bridge": False},  # "w/o IMLE/SB", regression, 76%
    "diffusion": {"action_generator": "diffusion", "use_bridge": False},  # "w/ diffusion", 66%
    "flow_matching": {"action_generator": "flow_matching", "use_bridge": False},  # "w/ flow", 72%
    "no_bridge": {"use_bridge": False},  # "w/o SB", IMLE alone, 86%
    "regression_prior": {"action_generator": "regression"},  # "w/o IMLE", regression prior + SB, 84%
    "first_order_schedule": {"bridge_noise_schedule": "first_order"},  # "w/ first-order schedule", 72%
}

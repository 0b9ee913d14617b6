"""The benchmarks package: every module answers --help, the measurements run at tiny sizes through the same
driver as the committed runs, a saved run re-renders to its report, and the memory rollouts record x_t and y_t."""

import importlib
import json
import math
import os
import subprocess
import sys
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
import torch
from lerobot.configs.types import FeatureType, PolicyFeature
from lerobot.datasets.lerobot_dataset import LeRobotDataset
from lerobot.utils.constants import ACTION, OBS_ENV_STATE, OBS_STATE

from benchmarks import (
    breakdown,
    camera_input_gap,
    feature_codec_gap,
    inference,
    latency,
    long_episode,
    memory_choices,
    rollouts,
    scan,
    training_memory,
)
from lerobot_chronos import feature_cache
from lerobot_chronos.configuration_chronos import ChronosConfig
from lerobot_chronos.modeling_chronos import ChronosPolicy
from lerobot_chronos.presets import CPU_PRESET
from lerobot_chronos.sim import record
from lerobot_chronos.sim.env_configs import HIDDEN_GOAL_MAZE_GYM_ID

REPO = Path(__file__).resolve().parents[1]
ABLATION_STEPS = 3000  # the budget of the ablation rows in docs/results.md
RESULTS = REPO / "benchmarks" / "results"
MODULES = ["inference", "latency", "long_episode", "scan", "training_memory", "breakdown", "task_success",
           "memory_choices", "memory_probe", "representation_figure", "expert_success", "training_cost", "smoothness",
           "allocator_cost", "camera_input_gap", "feature_codec_gap"]


@pytest.fixture()
def threads():
    """The thread count the measurements run at ("1", as in the committed runs); torch's is put back afterwards."""
    before = torch.get_num_threads()
    yield "1"
    torch.set_num_threads(before)


@pytest.mark.parametrize("name", MODULES)
def test_every_benchmark_module_answers_help(name, capsys):
    if name in ("representation_figure", "learning_curve"):
        pytest.importorskip("matplotlib")  # the bench extra
    module = importlib.import_module(f"benchmarks.{name}")
    with pytest.raises(SystemExit) as done:
        module.main(["--help"])
    assert done.value.code == 0
    assert capsys.readouterr().out.startswith("usage:")


def test_a_module_runs_with_python_m_and_its_json_renders_its_report(tmp_path, capsys):
    out = tmp_path / "scan.json"
    command = [sys.executable, "-m", "benchmarks.scan", "--scan-length", "16", "--scan-batches", "1", "2",
               "--scan-repeats", "1", "--out", str(out)]
    run = subprocess.run(command, cwd=REPO, capture_output=True, text=True)
    assert run.returncode == 0, run.stderr
    results = json.loads(out.read_text())
    assert results["command"].endswith("-m benchmarks.scan " + " ".join(command[3:]))
    assert [(r["what"], r["batch"]) for r in results["scan"]["rows"]] == [
        ("SelectiveSSM", 1), ("raw scan", 1), ("SelectiveSSM", 2), ("raw scan", 2)
    ]
    assert all(r["max_abs_diff"] < 1e-4 for r in results["scan"]["rows"])  # parallel and loop agree
    assert results["scan"]["shapes"]["d_model"] == CPU_PRESET["token_dim"]
    scan.main(["--render", str(out)])
    assert capsys.readouterr().out == run.stdout


def test_the_committed_inference_report_is_what_its_json_renders(capsys):
    inference.main(["--render", str(RESULTS / "inference_cpu.json")])
    assert capsys.readouterr().out == (RESULTS / "inference_cpu.md").read_text()


def test_latency_times_generating_and_queued_calls_of_each_candidate(tmp_path, threads):
    out = tmp_path / "latency.json"
    latency.main(["--settings", "state", "--skip-diffusion", "--repeats-state", "2", "--te-calls-state", "2",
                  "--queue-calls", "3", "--latency-threads", threads, "--threads", threads, "--out", str(out)])
    rows = {r["key"]: r for r in json.loads(out.read_text())["latency"][0]["rows"]}
    assert set(rows) == set(latency.LABELS) - {"diffusion"}
    for key, row in rows.items():
        queue = key.endswith("queue")
        assert all(len(g) == (1 if queue else 2) for g in row["raw_generating_call_s"])
        assert all(len(o) == (2 if queue else 0) for o in row["raw_other_call_s"])
        assert row["per_step_ms"] > 0
    assert rows["chronos_cpu_te"]["per_step_vs_chronos_cpu_te"] == 1.0
    assert rows["chronos_paper_te"]["params_m"] > 10 * rows["chronos_cpu_te"]["params_m"]


def test_a_queue_block_must_fit_in_one_chunk():
    with pytest.raises(ValueError, match="must lie within one chunk of 16 steps"):
        latency.Candidate("chronos_cpu_queue", None, "", cycle=16, calls_per_block=17, repeats=1, threads=[1])


def test_long_episode_windows_and_flags(tmp_path, threads, capsys):
    out = tmp_path / "flat.json"
    long_episode.main(["--flat-steps", "40", "--flat-window", "5", "--threads", threads, "--out", str(out)])
    flat = json.loads(out.read_text())["flat"]
    assert len(flat["raw_s"]) == len(flat["raw_fresh_s"]) == 40
    assert flat["early_window_t"] == [8, 12] and flat["late_window_t"] == [36, 40]
    assert len(flat["buckets"]) == 10 and flat["buckets"][-1]["t_to"] == 40
    with pytest.raises(SystemExit):
        long_episode.main(["--flat-window", "4"])
    assert "--flat-window must be odd, got 4" in capsys.readouterr().err


def test_training_memory_measures_each_length_in_a_fresh_process(tmp_path, threads):
    out = tmp_path / "memory.json"
    training_memory.main(["--mem-lengths", "6", "--train-steps", "2", "--threads", threads, "--out", str(out)])
    [row] = json.loads(out.read_text())["memory"]["rows"]
    assert row["length"] == 6 and row["peak_reset"] and row["peak_growth_mb"] >= 0
    assert len(row["step_s"]) == 2 and math.isfinite(row["loss"])


def test_breakdown_times_every_stage_of_select_action():
    row = breakdown.breakdown_row(with_image=False, size="cpu", calls=3)
    assert list(row["median_ms"]) == ["tokenizer (x_t)", "SSM step", "condition c_t", "IMLE generator",
                                      "bridge (5 field evals)", "temporal ensemble", breakdown.REST, "total"]
    assert row["median_ms"]["total"] > 0


def untrained_state_policy(env: gym.Env, observation: dict) -> ChronosPolicy:
    """A randomly initialised CPU_PRESET Chronos reading the env's joints and object poses, in eval mode."""
    return ChronosPolicy(ChronosConfig(
        input_features={
            OBS_STATE: PolicyFeature(type=FeatureType.STATE, shape=observation["agent_pos"].shape),
            OBS_ENV_STATE: PolicyFeature(type=FeatureType.ENV, shape=observation["environment_state"].shape),
        },
        output_features={ACTION: PolicyFeature(type=FeatureType.ACTION, shape=env.action_space.shape)},
        device="cpu",
        **CPU_PRESET,
    )).eval()


def test_record_episode_keeps_the_token_and_context_of_every_control_step(threads):
    torch.set_num_threads(int(threads))
    env = gym.make(HIDDEN_GOAL_MAZE_GYM_ID, max_episode_steps=20)  # the goal is over 100 steps away: 20 steps, then truncated
    observation, _ = env.reset(seed=0)
    policy = untrained_state_policy(env, observation)
    identity = lambda batch: batch  # noqa: E731  the random policy's units are the env's
    x, y, o = rollouts.record_episode(policy, identity, identity, env, seed=0)
    assert x.shape == y.shape == (20, CPU_PRESET["token_dim"]) and o.shape == (20, 7)
    assert o[0].tolist() == [*observation["agent_pos"], *observation["environment_state"]]
    assert abs(x[1:] - x[:-1]).max() > 0 and abs(y - x).max() > 0


def test_a_handover_executes_the_demonstration_before_the_policy_acts(tmp_path, threads):
    """memory_choices --handover: the recording's episode of a seed drives the env for its first T steps while the
    policy reads every observation, then the policy acts. Handed the whole demonstration, the episode succeeds and
    chooses the origin; handed half, it follows the demonstration to step T and the untrained policy after it; a
    recording of another task, a seed it did not record, and --handover without the recording are refused."""
    torch.set_num_threads(int(threads))
    root = tmp_path / "put_back"
    record.record_dataset("put_back", root, num_episodes=1, start_seed=5, progress=False)
    actions = memory_choices.demonstration_actions(root, "put_back", range(5, 6), steps=10_000)[5]
    env = rollouts.TASKS["put_back"].make_env([])
    observation, _ = env.reset(seed=5)
    policy = untrained_state_policy(env, observation)
    identity = lambda batch: batch  # noqa: E731
    reader, scenes = memory_choices.CHOICES["put_back"], []
    whole, success = rollouts.run_episode(policy, identity, identity, env, 5, leading_actions=actions,
                                          on_step=lambda: scenes.append(env.unwrapped.object_poses()))
    assert actions.shape == (env.unwrapped.aloha_task.episode_length, 14)
    assert memory_choices.demonstration_actions(root, "put_back", range(5, 6), steps=0)[5].shape == (0, 14)
    assert len(scenes) == len(whole) - 1 <= len(actions)  # the policy read every observation; success ends the episode
    assert success and reader.chosen(scenes) == [rollouts.TASKS["put_back"].remembered(env, 5)]
    half = len(actions) // 2
    handed, success = rollouts.run_episode(policy, identity, identity, env, 5, leading_actions=actions[:half])
    agreed = [np.array_equal(a["agent_pos"], b["agent_pos"]) for a, b in zip(whole, handed, strict=False)]
    assert all(agreed[: half + 1]) and not any(agreed[half + 2 :]) and not success
    _, _, o = rollouts.record_episode(policy, identity, identity, env, 5, leading_actions=actions)  # memory_probe's
    assert np.array_equal(o[:, :14], np.stack([w["agent_pos"] for w in whole[: len(o)]]))  # the demonstration's history

    with pytest.raises(ValueError, match="recording of 'put_back', not of --task 'swap'"):
        memory_choices.demonstration_actions(root, "swap", range(5, 6), steps=10)
    with pytest.raises(ValueError, match=r"did not record seeds \[6\]; it recorded 5-5"):
        memory_choices.demonstration_actions(root, "put_back", range(5, 7), steps=10)
    with pytest.raises(SystemExit):
        memory_choices.main(["--task", "put_back", "--policy", str(tmp_path), "--handover", "100"])


def test_camera_input_gap_feeds_the_recordings_decoded_frame_of_each_step_in_place_of_the_render(tmp_path, threads):
    """camera_input_gap: with the env's own renders passed as the frames, the pass is the render pass exactly (the
    same draws, the same actions executed); the recording's decoded AV1 frame of step t is the render of step t
    up to the codec's error, nearer to it than to the render 20 steps later, and it changes the policy's actions."""
    torch.set_num_threads(int(threads))
    root = tmp_path / "put_back_top"
    record.record_dataset("put_back", root, num_episodes=1, start_seed=5, cameras=["top"], image_height=240,
                          image_width=320, environment_state=False, video=True, progress=False)
    steps = 60
    actions = memory_choices.demonstration_actions(root, "put_back", range(5, 6), steps=steps)[5]
    env = rollouts.TASKS["put_back"].make_env(["top"])
    observation, _ = env.reset(seed=5)
    renders = []
    for action in actions:
        renders.append(observation["pixels"]["top"].copy())
        observation, *_ = env.step(action)
    policy = ChronosPolicy(ChronosConfig(
        input_features={
            OBS_STATE: PolicyFeature(type=FeatureType.STATE, shape=observation["agent_pos"].shape),
            "observation.images.top": PolicyFeature(type=FeatureType.VISUAL, shape=(3, 240, 320)),
        },
        output_features={ACTION: PolicyFeature(type=FeatureType.ACTION, shape=env.action_space.shape)},
        standardize_image_features=False,
        **{**CPU_PRESET, "pretrained_backbone_weights": None, "backbone_image_size": (48, 64)},
    )).eval()
    identity = lambda batch: batch  # noqa: E731  the random policy's units are the env's
    render = camera_input_gap.teacher_forced_errors(policy, identity, identity, env, 5, actions)
    assert render.shape == (steps,) and np.isfinite(render).all()
    again = camera_input_gap.teacher_forced_errors(policy, identity, identity, env, 5, actions, {"top": renders})
    assert np.array_equal(render, again)

    dataset = LeRobotDataset("local/put_back", root=root)
    decoded = camera_input_gap.decoded_frames(dataset, 0, ["top"], steps)["top"]
    assert len(decoded) == steps and decoded[0].shape == renders[0].shape and decoded[0].dtype == np.uint8
    gap = lambda a, b: np.abs(a.astype(float) - b.astype(float)).mean()  # noqa: E731
    assert all(gap(decoded[t], renders[t]) < min(2.0, gap(decoded[t], renders[t + 20])) for t in range(0, steps - 20, 10))
    from_decoded = camera_input_gap.teacher_forced_errors(policy, identity, identity, env, 5, actions, {"top": decoded})
    assert not np.array_equal(render, from_decoded)
    assert [part[:2] for part in camera_input_gap.part_means(render)] == [[0, 14], [15, 29], [30, 44], [45, 59]]


def test_feature_codec_gap_is_the_codec_against_the_motion_in_units_of_the_floored_deviation(tmp_path, capsys):
    """feature_codec_gap: decoded features that move at a constant rate per channel, renders a fixed offset away;
    the gap, the motion over the lag and their ratio are the closed forms at each floor of the deviation, a floor
    of 0 is refused, and the report renders from the JSON alone."""
    steps, lag = 30, 10
    rate = torch.tensor([[0.01, 0.2, 1.0], [0.05, 0.0, 0.3]], dtype=torch.float64)  # (M, d_f) change per step
    offset = torch.tensor([[0.02, 0.02, 0.5], [0.0, 0.1, 0.3]], dtype=torch.float64)  # the codec's, per channel
    std = torch.tensor([[0.005, 0.05, 2.0], [0.02, 0.001, 0.3]], dtype=torch.float64)
    decoded = torch.arange(steps, dtype=torch.float64)[:, None, None] * rate + 3.0
    floors = [0.001, 0.01, 0.1]
    rows = feature_codec_gap.codec_gaps(decoded + offset, decoded, std, floors, lag)
    for row, floor in zip(rows, floors, strict=True):
        scale = std.clamp_min(floor)
        assert row["floor"] == floor
        assert row["codec_gap"] == pytest.approx(float((offset / scale).mean()), rel=1e-9)
        assert row["motion"] == pytest.approx(float((lag * rate / scale).mean()), rel=1e-9)
        assert row["ratio"] == pytest.approx(row["codec_gap"] / row["motion"], rel=1e-12)
    assert rows[0]["codec_gap"] > rows[1]["codec_gap"] > rows[2]["codec_gap"]  # a higher floor shrinks the codec's share
    assert rows[0]["ratio"] > rows[2]["ratio"]
    constant = torch.stack([decoded[0]] * 4)  # a channel that never moves has deviation 0 before any floor
    assert bool((feature_cache.feature_statistics([constant], floor=0)[1] == 0).all())

    results = {"task": "put_back", "seeds": [0, 0], "steps": steps, "lag": lag, "command": "python -m x",
               "machine": "test", "feature_std_floor": 0.1, "pixel_gap": 0.001,
               "std_quantiles": {"0.1": 0.01, "0.5": 0.02, "0.9": 0.3}, "rows": rows}
    (tmp_path / "gap.json").write_text(json.dumps(results))
    feature_codec_gap.main(["--render", str(tmp_path / "gap.json")])
    report = capsys.readouterr().out
    with pytest.raises(SystemExit):
        feature_codec_gap.main(["--task", "put_back", "--demonstrations", "d", "--cache", "c", "--floors", "0", "0.1"])
    assert "--floors must be positive" in capsys.readouterr().err
    assert f"| 0.1 (FEATURE_STD_FLOOR) | {rows[2]['codec_gap']:.3f} | {rows[2]['motion']:.3f} | {rows[2]['ratio']:.2f} |" in report
    assert report.count("FEATURE_STD_FLOOR") == 1


@pytest.mark.parametrize(
    ("task", "policy"), [("put_back", "act"), ("hidden_goal_maze", "act"), ("transfer_cube", "diffusion")]
)
def test_task_success_from_pixels_is_refused_where_it_has_no_stock_env_or_policy(task, policy, capsys):
    from benchmarks import task_success

    with pytest.raises(SystemExit) as done:
        task_success.main(["--task", task, "--policy", policy, "--cameras", "top"])
    message = ("--cameras runs ['insertion', 'transfer_cube'] with --policy chronos or act, and put_back, "
               "put_back_long, swap, hidden_goal_maze with --policy chronos")
    assert done.value.code == 2 and message in capsys.readouterr().err


def test_task_success_trains_a_memory_task_from_the_camera_on_its_feature_cache(tmp_path, monkeypatch):
    """--task put_back_long --cameras top: a hub-format recording at 240x320 (video, no object poses), its feature
    cache, lerobot-train on the cache, lerobot-eval on chronos_aloha with the top camera and no object poses."""
    from benchmarks import task_success

    work, stages = tmp_path / "work", []

    monkeypatch.setattr(task_success, "RESULTS", tmp_path / "results")
    monkeypatch.setattr(task_success, "run_stage", _recording_stages(stages))
    monkeypatch.setattr(task_success, "success_rate", lambda out: 50.0)
    task_success.main(["--task", "put_back_long", "--policy", "chronos", "--cameras", "top", "--steps", "10",
                       "--window-frames", "6", "--work", str(work)])
    commands = dict(stages)
    assert list(commands) == ["record", "cache", "train", "eval"]
    record = commands["record"]
    assert record[record.index("--image-size") + 1 :][:2] == ["240", "320"] and "stock" not in record
    assert record[-2:] == ["--video", "--no-environment-state"]
    train = commands["train"]
    assert f"--dataset.root={work / 'cache_put_back_long_50_top'}" in train
    assert "--policy.max_episode_length=570" in train and "--policy.history_window_frames=6" in train
    evaluation = commands["eval"]
    for flag in ["--env.type=chronos_aloha", "--env.task=put_back_long", "--env.cameras=[top]",
                 "--env.environment_state=false", "--env.observation_height=240", "--env.observation_width=320"]:
        assert flag in evaluation
    row = json.loads((tmp_path / "results" / "put_back_long_chronos-window6x50-top_10steps.json").read_text())
    assert row["policy"] == "chronos-window6x50-top" and "--env.environment_state=false" in row["observations"]


@pytest.mark.parametrize("policy", ["act", "chronos"])
def test_task_success_fast_render_gives_act_and_chronos_the_images_of_the_memory_tasks(policy, tmp_path, monkeypatch):
    """--task transfer_cube --cameras top --fast-render: the hub-format recording at 240x320 fast rendering (not
    gym-aloha's stock 480x640), ACT trained on its video, Chronos on its feature cache, both evaluated on
    chronos_aloha with the top camera at 240x320 and no object poses; rows <policy>-top-fast."""
    from benchmarks import task_success

    work, stages = tmp_path / "work", []
    monkeypatch.setattr(task_success, "RESULTS", tmp_path / "results")
    monkeypatch.setattr(task_success, "run_stage", _recording_stages(stages))
    monkeypatch.setattr(task_success, "success_rate", lambda out: 50.0)
    task_success.main(["--task", "transfer_cube", "--policy", policy, "--cameras", "top", "--fast-render",
                       "--steps", "10", "--work", str(work)])
    commands = dict(stages)
    assert list(commands) == (["record", "cache", "train", "eval"] if policy == "chronos" else ["record", "train", "eval"])
    record = commands["record"]
    assert record[record.index("--image-size") + 1 :][:2] == ["240", "320"] and "stock" not in record
    data = work / ("cache_transfer_cube_50_top_fast" if policy == "chronos" else "data_transfer_cube_50_top_fast")
    assert f"--dataset.root={data}" in commands["train"]
    for flag in ["--env.type=chronos_aloha", "--env.task=transfer_cube", "--env.cameras=[top]",
                 "--env.environment_state=false", "--env.observation_height=240", "--env.observation_width=320"]:
        assert flag in commands["eval"]
    row = json.loads((tmp_path / "results" / f"transfer_cube_{policy}-top-fast_10steps.json").read_text())
    assert row["policy"] == f"{policy}-top-fast" and "fast rendering" in row["observations"]


@pytest.mark.parametrize("argv", [["--task", "transfer_cube", "--policy", "act", "--fast-render"],
                                  ["--task", "put_back", "--policy", "chronos", "--cameras", "top", "--fast-render"]])
def test_task_success_fast_render_needs_a_stock_task_from_the_camera(argv, capsys):
    from benchmarks import task_success

    with pytest.raises(SystemExit) as done:
        task_success.main(argv)
    assert done.value.code == 2 and "--fast-render renders ['insertion', 'transfer_cube'] from --cameras" in capsys.readouterr().err


def test_task_success_trains_the_maze_from_the_camera_without_the_shown_goal(tmp_path, monkeypatch):
    """--task hidden_goal_maze --cameras top: the maze recorder in the hub format (240x240 video, no goal), the
    feature cache, lerobot-eval on hidden_goal_maze with the camera and no environment state."""
    from benchmarks import task_success

    stages = []

    monkeypatch.setattr(task_success, "RESULTS", tmp_path / "results")
    monkeypatch.setattr(task_success, "run_stage", _recording_stages(stages))
    monkeypatch.setattr(task_success, "success_rate", lambda out: 50.0)
    task_success.main(["--task", "hidden_goal_maze", "--policy", "chronos", "--cameras", "top", "--steps", "10",
                       "--work", str(tmp_path / "work")])
    commands = dict(stages)
    assert list(commands) == ["record", "cache", "train", "eval"]
    assert commands["record"][0].endswith("lerobot-chronos-record-hidden-goal-maze")
    assert commands["record"][-2:] == ["--video", "--no-environment-state"]
    for flag in ["--env.type=hidden_goal_maze", "--env.cameras=[top]", "--env.environment_state=false"]:
        assert flag in commands["eval"]
    row = json.loads((tmp_path / "results" / "hidden_goal_maze_chronos-top_10steps.json").read_text())
    assert "240x240 AV1 video" in row["observations"] and "--env.type=hidden_goal_maze" in row["observations"]


def test_task_success_builds_the_cache_and_trains_at_another_backbone_input_size(tmp_path, monkeypatch, capsys):
    """--backbone-image-size H W: the cache at that size in its own folder, the policy trained with it (so the deployed
    encoder resizes the camera as the cache did), the row named -img<H>x<W>; refused without the camera or for ACT."""
    from benchmarks import task_success

    stages = []
    monkeypatch.setattr(task_success, "RESULTS", tmp_path / "results")
    monkeypatch.setattr(task_success, "run_stage", _recording_stages(stages))
    monkeypatch.setattr(task_success, "success_rate", lambda out: 50.0)
    task_success.main(["--task", "hidden_goal_maze", "--policy", "chronos", "--cameras", "top", "--steps", "10",
                       "--backbone-image-size", "120", "120", "--work", str(tmp_path / "work")])
    commands = dict(stages)
    cache = commands["cache"]
    assert cache[cache.index("--image-size") + 1 :][:2] == ["120", "120"]
    assert cache[cache.index("--output-root") + 1] == str(tmp_path / "work" / "cache_hidden_goal_maze_50_top_120x120")
    assert "--policy.backbone_image_size=[120,120]" in commands["train"]
    assert (tmp_path / "results" / "hidden_goal_maze_chronos-top-img120x120_10steps.json").exists()
    for argv in (["--policy", "chronos"], ["--policy", "act", "--cameras", "top"]):
        with pytest.raises(SystemExit) as done:
            task_success.main(["--task", "insertion", *argv, "--backbone-image-size", "120", "160"])
        assert done.value.code == 2 and "--backbone-image-size is the input size" in capsys.readouterr().err
    with pytest.raises(SystemExit) as done:
        task_success.main(["--task", "swap", "--policy", "chronos", "--cameras", "top", "--backbone-image-size", "0", "1"])
    assert done.value.code == 2 and "--backbone-image-size is a positive (h, w)" in capsys.readouterr().err


def _recording_stages(stages: list):
    """A stand-in for task_success.run_stage that appends (stage, command) to ``stages`` and leaves what each
    stage would: a dataset's info.json for record and cache, a checkpoint at step 10 for train."""

    def run_stage(stage, command, log):
        stages.append((stage, command))
        if stage in ("record", "cache"):
            root = Path(command[command.index("--root" if stage == "record" else "--output-root") + 1])
            (root / "meta").mkdir(parents=True)
            (root / "meta" / "info.json").write_text("{}")
        if stage == "train":
            _checkpoint(Path(next(a for a in command if a.startswith("--output_dir=")).split("=", 1)[1]), 10, 1.0)
        return 1.0

    return run_stage


def _checkpoint(train_dir: Path, step: int, saved_at: float) -> Path:
    state = train_dir / "checkpoints" / f"{step:06d}" / "training_state" / "training_step.json"
    state.parent.mkdir(parents=True)
    state.write_text(json.dumps({"step": step}))
    os.utime(state, (saved_at, saved_at))
    return state.parents[1]


def test_training_clock_counts_each_segment_up_to_its_last_checkpoint(tmp_path):
    """Run started at t=100 saves at 130 and 160, is killed at 190 (work after 160 lost), resumed at 1000 saves at
    1040: 30, 60, then 60 + 40 seconds of training."""
    from benchmarks.task_success import TrainingClock, saved_checkpoints

    clock = TrainingClock(tmp_path / "segments.json")
    clock.starts = [100.0, 1000.0]
    for step, saved_at in [(2, 130.0), (4, 160.0), (6, 1040.0)]:
        _checkpoint(tmp_path / "train", step, saved_at)
    (tmp_path / "train" / "checkpoints" / "000008").mkdir()  # interrupted mid-save: not a checkpoint
    checkpoints = saved_checkpoints(tmp_path / "train")
    assert list(checkpoints) == [2, 4, 6]
    assert clock.seconds(checkpoints) == {2: 30.0, 4: 60.0, 6: 100.0}
    clock.start_segment()
    assert TrainingClock(tmp_path / "segments.json").starts == clock.starts  # kept across invocations
    clock.start_run()  # the folder removed and the pair run again: the old starts do not count
    assert len(TrainingClock(tmp_path / "segments.json").starts) == 1


def test_evaluate_saved_evaluates_only_the_curve_points_missing_and_writes_no_row(tmp_path, monkeypatch, capsys):
    """A 10-step ACT curve run interrupted after saving steps 2, 4 and 6, step 2 already on the curve: --evaluate-saved
    runs lerobot-eval on step 6's weights, then step 4's (the latest first), adds those points in step order, trains
    nothing and writes no result row; a run with no checkpoint yet is refused before anything is recorded."""
    from benchmarks import task_success

    work, results = tmp_path / "work", tmp_path / "results"
    (work / "data_transfer_cube_50" / "meta").mkdir(parents=True)
    (work / "data_transfer_cube_50" / "meta" / "info.json").write_text("{}")
    train_dir = work / "train_transfer_cube_act"
    for step, saved_at in [(2, 130.0), (4, 160.0), (6, 190.0)]:
        _checkpoint(train_dir, step, saved_at)
    (work / "train_transfer_cube_act_segments.json").write_text(json.dumps([100.0]))
    results.mkdir()
    curve = results / "curve_transfer_cube_act_10steps.json"
    curve.write_text(json.dumps({"points": [{"step": 2, "train_seconds": 30, "success_percent": 10.0, "eval_seconds": 1}]}))
    stages = []
    monkeypatch.setattr(task_success, "RESULTS", results)
    monkeypatch.setattr(task_success, "run_stage", lambda stage, command, log: stages.append((stage, command)) or 5.0)
    monkeypatch.setattr(task_success, "success_rate", lambda out: 40.0)
    argv = ["--task", "transfer_cube", "--policy", "act", "--steps", "10", "--save-every", "2", "--curve",
            "--work", str(work)]
    task_success.main([*argv, "--evaluate-saved"])
    assert [stage for stage, _ in stages] == ["eval", "eval"]
    for (_, command), step in zip(stages, ["000006", "000004"], strict=True):
        assert any(str(train_dir / "checkpoints" / step / "pretrained_model") in arg for arg in command)
    points = json.loads(curve.read_text())["points"]
    assert [(p["step"], p["train_seconds"], p["success_percent"]) for p in points] == [
        (2, 30, 10.0), (4, 60, 40.0), (6, 90, 40.0)]
    assert sorted(p.name for p in results.iterdir()) == [curve.name]
    assert "evaluated the saved checkpoints" in capsys.readouterr().out
    with pytest.raises(SystemExit, match="has no saved checkpoint to evaluate yet"):
        task_success.main([*argv, "--evaluate-saved", "--work", str(tmp_path / "empty")])
    assert len(stages) == 2  # refused before recording any data


def test_an_interrupted_evaluation_in_blocks_keeps_its_finished_blocks_and_one_process_starts_afresh(tmp_path,
                                                                                                       monkeypatch):
    """A 10-step ACT curve run whose step-6 evaluation was interrupted after one block: evaluated again in blocks
    (--eval-workers 2), the block it finished stays for parallel_eval.run_block to reuse; on one process
    (no blocks) the interrupted folder is cleared first."""
    from benchmarks import task_success

    work, results = tmp_path / "work", tmp_path / "results"
    (work / "data_transfer_cube_50" / "meta").mkdir(parents=True)
    (work / "data_transfer_cube_50" / "meta" / "info.json").write_text("{}")
    _checkpoint(work / "train_transfer_cube_act", 6, 190.0)
    (work / "train_transfer_cube_act_segments.json").write_text(json.dumps([100.0]))
    results.mkdir()
    finished_block = work / "eval_transfer_cube_act_6of10steps" / "blocks" / "1000-1009" / "block.json"
    monkeypatch.setattr(task_success, "RESULTS", results)
    monkeypatch.setattr(task_success, "success_rate", lambda out: 40.0)
    kept = []
    monkeypatch.setattr(task_success, "run_stage", lambda stage, command, log: kept.append(finished_block.exists()) or 5.0)
    argv = ["--task", "transfer_cube", "--policy", "act", "--steps", "10", "--save-every", "2", "--curve",
            "--evaluate-saved", "--work", str(work)]
    for workers, expected in [("2", True), ("1", False)]:
        (results / "curve_transfer_cube_act_10steps.json").unlink(missing_ok=True)
        finished_block.parent.mkdir(parents=True, exist_ok=True)
        finished_block.write_text("{}")
        task_success.main([*argv, "--eval-workers", workers])
        assert kept[-1] is expected


def _finished_act_run(tmp_path: Path, checkpoints_saved_at: list[tuple[int, float]]) -> tuple[Path, Path]:
    """A finished 10-step ACT run of transfer_cube in a work folder (its data, checkpoints saved at the given times,
    ``last`` at step 10 with its train config, a clock started at t=100) and an empty results folder."""
    work, results = tmp_path / "work", tmp_path / "results"
    (work / "data_transfer_cube_50" / "meta").mkdir(parents=True)
    (work / "data_transfer_cube_50" / "meta" / "info.json").write_text("{}")
    train_dir = work / "train_transfer_cube_act"
    for step, saved_at in checkpoints_saved_at:
        _checkpoint(train_dir, step, saved_at)
    (train_dir / "checkpoints" / "last").symlink_to("000010")
    (train_dir / "checkpoints" / "000010" / "pretrained_model").mkdir()
    (train_dir / "checkpoints" / "000010" / "pretrained_model" / "train_config.json").write_text(json.dumps({"steps": 10}))
    (work / "train_transfer_cube_act_segments.json").write_text(json.dumps([100.0]))
    results.mkdir()
    return work, results


def test_a_finished_curve_run_resumed_without_curve_takes_its_final_point_as_the_row(tmp_path, monkeypatch):
    """A 10-step ACT curve run stopped after its first point (the latest checkpoint, step 10): --resume without
    --curve trains nothing, evaluates nothing, and writes the row with that point's success and seconds."""
    from benchmarks import task_success

    work, results = _finished_act_run(tmp_path, [(5, 130.0), (10, 160.0)])
    (results / "curve_transfer_cube_act_10steps.json").write_text(json.dumps(
        {"points": [{"step": 10, "train_seconds": 60, "success_percent": 30.0, "eval_seconds": 7}]}))
    stages = []
    monkeypatch.setattr(task_success, "RESULTS", results)
    monkeypatch.setattr(task_success, "run_stage", lambda stage, command, log: stages.append(stage) or 5.0)
    task_success.main(["--task", "transfer_cube", "--policy", "act", "--steps", "10", "--save-every", "5", "--resume",
                       "--work", str(work)])
    assert stages == []
    row = json.loads((results / "transfer_cube_act_10steps.json").read_text())
    assert row["success_percent"] == 30.0 and row["seconds"]["train"] == 60 and row["seconds"]["eval"] == 7


def test_an_extended_run_evaluated_again_with_resume_keeps_the_training_its_row_records(tmp_path, monkeypatch):
    """A 10-step ACT run trained on from step 5 with --extend (its clock covers only the first 5 steps): evaluated
    again with --resume, it trains nothing and its new row keeps the extension's training seconds and step."""
    from benchmarks import task_success

    work, results = _finished_act_run(tmp_path, [(5, 130.0), (10, 400.0)])
    (results / "transfer_cube_act_10steps.json").write_text(json.dumps(
        {"resumed_from_step": 5, "success_percent": 10.0, "seconds": {"train": 321, "eval": 9}}))
    stages = []
    monkeypatch.setattr(task_success, "RESULTS", results)
    monkeypatch.setattr(task_success, "success_rate", lambda out: 40.0)
    monkeypatch.setattr(task_success, "run_stage", lambda stage, command, log: stages.append(stage) or 5.0)
    task_success.main(["--task", "transfer_cube", "--policy", "act", "--steps", "10", "--resume", "--work", str(work)])
    assert stages == ["eval"]
    row = json.loads((results / "transfer_cube_act_10steps.json").read_text())
    assert row["success_percent"] == 40.0 and row["resumed_from_step"] == 5
    assert row["seconds"]["train"] == 321 and row["seconds"]["eval"] == 5


def test_task_success_refuses_bridge_steps_without_a_bridge(capsys):
    from benchmarks import task_success

    with pytest.raises(SystemExit) as done:
        task_success.main(["--task", "insertion", "--policy", "chronos", "--ablation", "regression", "--eval-bridge-steps", "3"])
    assert done.value.code == 2 and "needs the bridge, which the ablation regression has not" in capsys.readouterr().err


@pytest.mark.parametrize(("argv", "message"), [
    (["--resume", "--extend"], "one or the other"),
    (["--save-every", "0"], "--save-every is a number of steps"),
    (["--steps", "10", "--save-every", "20"], "at most --steps"),
    (["--curve"], "--curve evaluates the checkpoints that --save-every N writes"),
    (["--ablation", "no_bridge"], "for --policy chronos only"),
    (["--evaluate-saved"], "--evaluate-saved evaluates a --curve run's saved checkpoints"),
    (["--save-every", "5", "--curve", "--evaluate-saved", "--resume"], "without --resume or --extend"),
])
def test_task_success_refuses_contradictory_schedules(argv, message, capsys):
    from benchmarks import task_success

    with pytest.raises(SystemExit) as done:
        task_success.main(["--task", "transfer_cube", "--policy", "act", *argv])
    assert done.value.code == 2 and message in capsys.readouterr().err


@pytest.mark.parametrize(("argv", "message"), [
    (["--policy", "act", "--window-frames", "6"], "is Chronos's window baseline, for --policy chronos only"),
    (["--policy", "chronos", "--window-stride", "30"], "is Chronos's window baseline, for --policy chronos only"),
    (["--policy", "chronos", "--window-frames", "0"], "`history_window_frames` is the number k of frames"),
    (["--policy", "chronos", "--window-frames", "9"], "spans (k-1)*s + 1 = 401 steps, longer than max_episode_length=400"),
    (["--policy", "chronos", "--window-frames", "6", "--markovian"], "are two different baselines"),
])
def test_task_success_refuses_a_window_chronos_cannot_train(argv, message, capsys):
    from benchmarks import task_success

    with pytest.raises(SystemExit) as done:
        task_success.main(["--task", "transfer_cube", *argv])
    assert done.value.code == 2 and message in capsys.readouterr().err


def test_task_success_names_the_window_run_by_its_frames_and_stride(monkeypatch):
    from benchmarks import task_success

    names = []
    monkeypatch.setattr(task_success, "run", lambda args: names.append(task_success.run_name(args)))
    task_success.main(["--task", "put_back", "--policy", "chronos", "--window-frames", "6"])
    task_success.main(["--task", "put_back", "--policy", "chronos", "--window-frames", "3", "--window-stride", "20"])
    assert names == ["chronos-window6x50", "chronos-window3x20"]


@pytest.mark.parametrize("flag, value, name, bad, message", [
    ("--ssm-dt-min", "1e-4", "chronos-dt0.0001-h100", "0.1", "--ssm-dt-min is the SSM's smallest initial step size"),
    ("--chunk-size", "48", "chronos-c48-h100", "0", "--chunk-size is a positive action chunk length"),
])
def test_task_success_names_a_chronos_setting_run_and_refuses_a_bad_value(flag, value, name, bad, message,
                                                                         monkeypatch, capsys):
    from benchmarks import task_success

    names = []
    monkeypatch.setattr(task_success, "run", lambda args: names.append(task_success.run_name(args)))
    task_success.main(["--task", "put_back", "--policy", "chronos", flag, value, "--head-loss-steps", "100"])
    assert names == [name]
    for argv in (["--policy", "chronos", flag, bad], ["--policy", "act", flag, value]):
        with pytest.raises(SystemExit) as done:
            task_success.main(["--task", "put_back", *argv])
        assert done.value.code == 2 and message in capsys.readouterr().err


def test_wilson_interval_matches_its_closed_forms():
    from benchmarks.common import wilson_interval

    low, high = wilson_interval(0, 10)  # no success: [0, z^2 / (n + z^2)]
    assert low == 0.0 and math.isclose(high, 1.96**2 / (10 + 1.96**2))
    low, high = wilson_interval(25, 50)  # symmetric about 1/2
    assert math.isclose(low + high, 1.0) and math.isclose(high - low, 2 * 1.96 * math.sqrt(0.25 / 50 + 1.96**2 / 1e4) / (1 + 1.96**2 / 50))
    assert wilson_interval(50, 50)[1] == 1.0


def test_the_results_table_in_the_docs_is_the_one_task_success_prints():
    from benchmarks import task_success

    assert task_success.table() in (REPO / "docs" / "results.md").read_text()


def test_ablation_tables_pool_seeds_and_keep_other_rows_out(tmp_path, monkeypatch):
    from benchmarks import task_success
    from benchmarks.common import wilson_interval

    monkeypatch.setattr(task_success, "RESULTS", tmp_path)

    def row(name, seed, success, jerk, steps=3000, smoothness=True):
        r = {"task": "insertion", "policy": name, "train_steps": steps, "train_seed": seed, "eval_episodes": 50,
             "success_percent": success, "policy_flags": {}, "demonstrations": 50, "batch_size": "2 episodes",
             "seconds": {"train": 1}, "eval_seeds": [1000, 1049]}
        if smoothness:
            r |= {"mean_abs_jerk": jerk, "chunk_jump": 2 * jerk}
        (tmp_path / f"insertion_{name}_{steps}steps.json").write_text(json.dumps(r))

    row("chronos", 0, 80.0, 0.01)
    row("chronos-seed1", 1, 60.0, 0.03)
    row("chronos-no_bridge", 0, 50.0, 0.02)
    row("chronos-bridge1", 0, 70.0, 0.05)
    row("chronos-markovian", 0, 10.0, 0.1)  # not a row of the paper's ablation
    row("chronos-regression", 0, 30.0, 0.1, steps=1000)  # another budget
    row("chronos-diffusion", 0, 30.0, 0.1, smoothness=False)  # evaluated without the smoothness metric
    row("diffusion", 0, 20.0, 0.1)  # LeRobot's Diffusion Policy, not the ablation
    table = task_success.ablation_table("insertion", 3000).splitlines()
    assert len(table) == 4, table
    low, high = wilson_interval(70, 100)  # the full model's two seeds pooled: 40 + 30 of 100
    assert table[2] == (f"| full | - | 0: 80%, 1: 60% | 70% (70/100) | {100 * low:.0f}-{100 * high:.0f}% | 0.02 | 0.04 | 90% |")
    assert table[3].startswith("| no_bridge | use_bridge=False | 0: 50% | 50% (25/50) |") and table[3].endswith("| 86% |")
    steps_table = task_success.bridge_steps_table("insertion", 3000).splitlines()
    assert [line.split(" | ")[0] for line in steps_table[2:]] == ["| 1", "| 5"]  # the run's own row is N = 5
    assert steps_table[2].endswith("| 0.05 | 0.1 | 84% |")
    listed = task_success.table()
    assert "| chronos |" in listed and "chronos-seed1" not in listed and "no_bridge" not in listed
    assert "chronos-markovian" in listed and "chronos-bridge1" not in listed and "| diffusion |" in listed


def test_memory_table_has_each_history_variant_from_the_state_and_the_camera_with_its_choices(tmp_path, monkeypatch):
    """put_back_long from the state, then from the camera: the whole history, the window and none, one line each
    with success, interval and choice counts; an ACT row and a precision task are not in it; a row evaluated
    without --smoothness shows no counts."""
    from benchmarks import task_success
    from benchmarks.common import wilson_interval

    def row(policy, flags, success, choices=None, task="put_back_long"):
        observations = "observation.images.top + observation.state" if policy.endswith("-top") else "observation.state"
        r = {"task": task, "policy": policy, "policy_flags": flags, "success_percent": success, "eval_episodes": 50,
             "eval_seeds": [1000, 1049], "train_steps": 4000, "batch_size": "2 episodes", "observations": observations}
        if choices is not None:
            r["choices"] = choices
        (tmp_path / f"{task}_{policy}_4000steps.json").write_text(json.dumps(r))

    monkeypatch.setattr(task_success, "RESULTS", tmp_path)
    row("chronos-h100-top", {}, 96.0, {"success": 48, "right choice, not completed": 2})
    row("chronos-h100-window6x50-top", {"history_window_frames": 6, "history_window_stride": 50}, 30.0,
        {"success": 15, "right choice, not completed": 1, "wrong choice": 30, "no choice made": 4})
    row("chronos-h100-markovian-top", {"markovian": True}, 34.0)
    row("chronos", {}, 90.0, {"success": 45, "wrong choice": 5})  # state only
    row("act-top", {}, 0.0, task="put_back_long")
    row("chronos-top", {}, 85.0, task="transfer_cube")
    lines = task_success.memory_table().splitlines()
    assert len(lines) == 6 and all(line.count("|") == lines[0].count("|") for line in lines)
    assert lines[2].startswith("| put_back_long | 33% | chronos | state | the whole episode | 90% (45/50) |") and "| 0 | 5 | 0 |" in lines[2]
    low, high = wilson_interval(48, 50)
    assert lines[3] == (f"| put_back_long | 33% | chronos-h100-top | camera | the whole episode | 96% (48/50) | {100 * low:.0f}-{100 * high:.0f}% "
                        "| 2 | 0 | 0 | 4000 | 2 episodes | 50 (1000-1049) |")
    assert "| window of 6 frames 50 steps apart (span 250) | 30% (15/50) |" in lines[4] and "| 1 | 30 | 4 |" in lines[4]
    assert lines[5].startswith("| put_back_long | 33% | chronos-h100-markovian-top | camera | none (markovian) | 34% (17/50) |") and "| - | - | - |" in lines[5]


def test_the_ablation_tables_in_the_docs_are_the_ones_task_success_prints():
    from benchmarks import task_success

    docs = (REPO / "docs" / "results.md").read_text()
    assert task_success.ablation_table("insertion", ABLATION_STEPS) in docs
    assert task_success.bridge_steps_table("insertion", ABLATION_STEPS) in docs


def test_learning_curve_plots_every_policy_of_the_task(tmp_path):
    pytest.importorskip("matplotlib")
    from benchmarks import learning_curve

    state, camera = "observation.state + observation.environment_state", "observation.images.top + observation.state"
    for policy, batch, observations in [("act", "8 frames", state), ("chronos", "2 episodes", state),
                                        ("chronos-top-fast", "2 episodes", camera)]:
        points = [{"step": step, "train_seconds": 600 * step, "success_percent": 10.0 * step, "eval_seconds": 60}
                  for step in (4, 2)]
        curve = {"task": "transfer_cube", "policy": policy, "observations": observations, "batch_size": batch,
                 "train_steps": 4, "eval_episodes": 50, "machine": "test", "points": points}
        (tmp_path / f"curve_transfer_cube_{policy}_4steps.json").write_text(json.dumps(curve))
    curves = learning_curve.load_curves("transfer_cube", tmp_path)
    assert [c["policy"] for c in curves] == ["act", "chronos"] and [p["step"] for p in curves[0]["points"]] == [2, 4]
    assert [c["policy"] for c in learning_curve.load_curves("transfer_cube", tmp_path, camera=True)] == [
        "chronos-top-fast"]
    assert learning_curve.curve_label(curves[1]) == "chronos (2 episodes per step, 4-step schedule)"
    curves[0]["train_steps"] = 10  # a run interrupted after step 4 of 10
    assert learning_curve.curve_label(curves[0]) == "act (8 frames per step, 10-step schedule, evaluated to step 4)"
    out = tmp_path / "curve.png"
    learning_curve.main(["--task", "transfer_cube", "--results", str(tmp_path), "--out", str(out)])
    assert out.read_bytes().startswith(b"\x89PNG")
    learning_curve.main(["--task", "transfer_cube", "--camera", "--results", str(tmp_path), "--out", str(out)])
    assert out.read_bytes().startswith(b"\x89PNG")
    with pytest.raises(SystemExit, match="No curve files"):
        learning_curve.main(["--task", "insertion", "--results", str(tmp_path), "--out", str(out)])


def test_a_camera_envs_observation_batched_for_one_episode_is_what_lerobot_preprocesses():
    """benchmarks.rollouts' episode loop on a camera env: the rendered image (which comes with negative strides)
    and the joints become LeRobot's batch of one."""
    import gymnasium as gym
    from lerobot.envs.utils import preprocess_observation

    from benchmarks.rollouts import batched
    from lerobot_chronos.sim.env_configs import GYM_ID

    env = gym.make(GYM_ID, task="put_back", cameras=["top"], observation_height=48, observation_width=64)
    observation, _ = env.reset(seed=0)
    env.close()
    batch = preprocess_observation(batched(observation))
    assert batch["observation.images.top"].shape == (1, 3, 48, 64) and batch["observation.state"].shape == (1, 14)
    assert batch["observation.images.top"][0].permute(1, 2, 0).mul(255).round().byte().numpy().tolist() == \
        observation["pixels"]["top"].tolist()


def test_every_bar_of_the_results_figure_is_a_committed_result_file_with_a_known_colour():
    """README's figure draws only committed rows: a bar naming a missing file, or a policy without a colour, fails
    here rather than when the figure is next drawn."""
    from benchmarks import results_figure

    stems = [stem for *_, bar_stems in results_figure.HEADLINE for stem in bar_stems]
    assert [s for s in stems if not (results_figure.RESULTS / f"{s}.json").exists()] == []
    assert {name.split()[0] for _, _, name, _ in results_figure.HEADLINE} <= set(results_figure.COLOURS)

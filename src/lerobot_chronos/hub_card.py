"""The Hub model card of a Chronos checkpoint, written by LeRobot's push path (``ChronosPolicy.generate_model_card``).

It keeps the YAML metadata LeRobot writes (license, library_name, pipeline_tag, tags, model_name, datasets) and
adds what a visitor needs to use a plugin checkpoint: the ``pip install`` of the plugin at the version that saved
it, the method and its paper, the size and configuration, the backbone, the training data and a ``lerobot-eval``
command.

What the card can know, and from where:
- size, configuration, backbone, cameras: the policy and its config;
- whether the frozen image features were cached: ``ChronosPolicy.feature_cache`` of a policy built on its
  training data (``lerobot-train``'s push), else the cache of the ``dataset_meta`` passed to the push; a policy
  loaded with ``from_pretrained`` and pushed without its dataset cannot tell (the config records the cameras, not
  how their features were computed), and the card says so;
- the training dataset: the train config's ``dataset.repo_id``; a ``local/`` repo id or a ``dataset.root`` means
  the data was read from a folder, and the card names it without linking a Hub page that may not exist;
- the env of the ``lerobot-eval`` command: an ALOHA task named in the dataset's repo id (``aloha_sim_<task>_scripted``,
  the recorder's default, or LeRobot's ``aloha_sim_<task>_human``; a cache's source dataset), with the policy's
  inputs; otherwise a generic form.
"""

from __future__ import annotations

import dataclasses
import re
from importlib.metadata import version
from typing import TYPE_CHECKING

from huggingface_hub import ModelCard, ModelCardData
from lerobot.configs import PreTrainedConfig
from lerobot.configs.types import FeatureType
from lerobot.policies.pretrained import _build_card_context  # LeRobot's own card values (pinned lerobot 0.6.x)
from lerobot.utils.constants import OBS_ENV_STATE, OBS_IMAGES

from lerobot_chronos.configuration_chronos import ChronosConfig
from lerobot_chronos.feature_cache import CACHE_COMMAND, FeatureCache
from lerobot_chronos.presets import CPU_PRESET

if TYPE_CHECKING:
    from lerobot.configs.train import TrainPipelineConfig
    from lerobot.datasets import LeRobotDatasetMetadata

    from lerobot_chronos.modeling_chronos import ChronosPolicy

DISTRIBUTION = "lerobot_policy_chronos"
TAGS = {"robotics", "lerobot", "chronos", DISTRIBUTION, "imitation-learning", "state-space-model"}
PAPER_TITLE = "Chronos: A Physics-Informed Full-History Framework for Non-Markovian Long-Horizon Manipulation"
PAPER_AUTHORS = (
    "Yulin Zhou", "Yimeng Wang", "Nengyu Wang", "Shaojia Xing", "Shiyun Tu", "Xiang Li", "Jingkai Zhang",
    "Ningbo Jiang", "Yuankai Lin", "Hua Yang", "Xiangrui Zeng", "Zhouping Yin",
)
PAPER_URL = "https://github.com/yulinzhouZYL/Chronos"  # the paper's "Project page and code"
PAPER_BIBTEX = f"""@misc{{zhou_chronos,
    title = {{{PAPER_TITLE}}},
    author = {{{" and ".join(f"{n.split()[-1]}, {' '.join(n.split()[:-1])}" for n in PAPER_AUTHORS)}}},
    howpublished = {{\\url{{{PAPER_URL}}}}},
    note = {{IEEE Transactions on Robotics, under review}}
}}"""
LEROBOT_BIBTEX = """@misc{cadene2024lerobot,
    author = {Cadene, Remi and Alibert, Simon and Soare, Alexander and Gallouedec, Quentin and Zouitine, Adil and Palma, Steven and Kooijmans, Pepijn and Aractingi, Michel and Shukor, Mustafa and Aubakirova, Dana and Russi, Martino and Capuano, Francesco and Pascal, Caroline and Choghari, Jade and Moss, Jess and Wolf, Thomas},
    title = {LeRobot: State-of-the-art Machine Learning for Real-World Robotics in Pytorch},
    howpublished = "\\url{https://github.com/huggingface/lerobot}",
    year = {2024}
}"""  # LeRobot's card cites it (lerobot/templates/lerobot_modelcard_template.md)
# LeRobot's stock gym-aloha env of each precision task (``lerobot-eval --env.type=aloha``).
STOCK_ALOHA_TASKS = {"transfer_cube": "AlohaTransferCube-v0", "insertion": "AlohaInsertion-v0"}
ALOHA_REPO = re.compile(r"aloha_sim_([a-z_]+?)_(?:scripted|human)")

TEMPLATE = """---
{{ card_data }}
---

# Chronos policy{% if policy_repo_id %} `{{ policy_repo_id }}`{% endif %}

Loading this checkpoint needs the Chronos plugin for LeRobot, at the version that saved it:
`pip install {{ distribution }}=={{ plugin_version }}`. LeRobot then finds `--policy.type=chronos` by itself
(`lerobot-eval --policy.path=...`, or `ChronosPolicy.from_pretrained` in Python); without the plugin it does not
know the policy type `chronos`.

**Chronos** is the method of *{{ paper_title }}* ({{ paper_authors }}; project page and code: <{{ paper_url }}>):
one state token per control step, a selective state-space model over the whole episode, an IMLE prior that
proposes an action chunk and a second-order bridge that refines it. This checkpoint was trained with
`{{ distribution }}`, an independent PyTorch implementation as a [LeRobot](https://github.com/huggingface/lerobot)
policy plugin.

## Model

- **Parameters:** {{ parameters }}
- **Configuration:** {{ configuration }}
- **Image backbone:** {{ backbone }}
- **Frozen image features:** {{ features }}
- **License:** {{ license }}
{% if robot_type %}- **Robot type:** `{{ robot_type }}`
{% endif %}
## Training dataset

{% if dataset_link %}- **Repository:** [{{ dataset_repo_id }}](https://huggingface.co/datasets/{{ dataset_repo_id }})
{% else %}- **Dataset:** `{{ dataset_repo_id }}`, local: read from a folder on the training machine, not from the
  Hugging Face Hub, so it is not linked.
{% endif %}{% if dataset %}- **Episodes:** {{ dataset.episodes }}
- **Frames:** {{ dataset.frames }}
- **Frame rate:** {{ dataset.fps }} FPS
{% if dataset.tasks %}- **Task(s):** {% for task in dataset.tasks %}"{{ task }}"{% if not loop.last %}, {% endif %}{% endfor %}
{% endif %}{% endif %}
{% if input_features or output_features %}## Inputs & Outputs

| Feature | Direction | Type | Shape |
| --- | --- | --- | --- |
{% for name, feature in input_features.items() %}| `{{ name }}` | input | {{ feature.type.value }} | `{{ feature.shape }}` |
{% endfor %}{% for name, feature in output_features.items() %}| `{{ name }}` | output | {{ feature.type.value }} | `{{ feature.shape }}` |
{% endfor %}
{% endif %}{% if training %}## Training configuration

| Setting | Value |
| --- | --- |
| Training steps | {{ training.steps }} |
| Batch size (whole episodes) | {{ training.batch_size }} |
{% if training.optimizer %}| Optimizer | {{ training.optimizer }} |
{% endif %}{% if training.lr %}| Learning rate | {{ training.lr }} |
{% endif %}{% if training.seed is not none %}| Seed | {{ training.seed }} |
{% endif %}| LeRobot version | {{ training.lerobot_version }} |
| {{ distribution }} version | {{ plugin_version }} |

{% endif %}## Evaluate

```bash
pip install {{ distribution }}=={{ plugin_version }}
{{ eval_command }}
```

{{ eval_note }}

## Citation

```bibtex
{{ paper_bibtex }}
{{ lerobot_bibtex }}
```
"""


def model_card(
    policy: ChronosPolicy,
    dataset_repo_id: str,
    license: str | None,
    tags: list[str] | None,
    cfg: TrainPipelineConfig | None = None,
    dataset_meta: LeRobotDatasetMetadata | None = None,
) -> ModelCard:
    """The card of ``policy``, from what ``PreTrainedPolicy.generate_model_card`` receives (module docstring)."""
    config = policy.config
    dataset_root = cfg.dataset.root if cfg is not None else None
    hub_dataset = not dataset_repo_id.startswith("local/") and dataset_root is None
    card_data = ModelCardData(
        license=license or "apache-2.0",
        library_name="lerobot",
        pipeline_tag="robotics",
        tags=sorted(TAGS.union(tags or [])),
        model_name=config.type,
        datasets=[dataset_repo_id] if hub_dataset else None,
    )
    cache = policy.feature_cache or FeatureCache.find(dataset_meta)
    context = _build_card_context(cfg, dataset_meta, config.input_features, config.output_features)
    repo_id = config.repo_id or "<hf_user>/<policy_repo_id>"
    command, note = eval_command(repo_id, config, cache.manifest.source_repo_id if cache else dataset_repo_id)
    card = ModelCard.from_template(
        card_data,
        template_str=TEMPLATE,
        **context,
        policy_repo_id=config.repo_id,
        distribution=DISTRIBUTION,
        plugin_version=version(DISTRIBUTION),
        paper_title=PAPER_TITLE,
        paper_authors=", ".join(PAPER_AUTHORS[:-1]) + " and " + PAPER_AUTHORS[-1],
        paper_url=PAPER_URL,
        paper_bibtex=PAPER_BIBTEX,
        lerobot_bibtex=LEROBOT_BIBTEX,
        parameters=parameter_count(policy),
        configuration=configuration(config),
        backbone=backbone(config),
        features=image_features(config, cache, dataset_meta is not None),
        dataset_repo_id=dataset_repo_id,
        dataset_link=hub_dataset,
        eval_command=command,
        eval_note=note,
    )
    card.validate()  # as LeRobot's card: the Hub checks the YAML metadata
    return card


def parameter_count(policy) -> str:
    """'1,234,567 (1.2M), 11,176,512 of them in the frozen image backbone' (the frozen part only if there is one)."""
    total = sum(p.numel() for p in policy.parameters())
    frozen = sum(p.numel() for p in policy.parameters() if not p.requires_grad)
    text = f"{total:,} ({_short(total)})"
    return text + (f", {frozen:,} of them in the frozen image backbone" if frozen else "")


def _short(n: int) -> str:
    for size, unit in ((1e9, "B"), (1e6, "M"), (1e3, "K")):
        if n >= size:
            return f"{n / size:.1f}{unit}"
    return str(n)


def configuration(config: ChronosConfig) -> str:
    """``CPU_PRESET`` if the config sets every field of it, the paper's if it keeps ChronosConfig's defaults there,
    else custom; each followed by the other Chronos fields that differ from ChronosConfig's defaults."""
    changed = config_differences(config)
    if all(getattr(config, k) == v for k, v in CPU_PRESET.items()):
        name, rest = "`lerobot_chronos.presets.CPU_PRESET`, the CPU-sized Chronos", changed.keys() - CPU_PRESET.keys()
    elif not changed.keys() & CPU_PRESET.keys():
        name, rest = "the paper's (`ChronosConfig`'s defaults)", changed.keys()
    else:
        name, rest = "custom", changed.keys()
    if not rest:
        return name
    return f"{name}, with " + ", ".join(f"`{k}={changed[k]!r}`" for k in sorted(rest))


def config_differences(config: ChronosConfig) -> dict:
    """ChronosConfig's own fields (not LeRobot's PreTrainedConfig's) whose value differs from the default."""
    lerobot_fields = {f.name for f in dataclasses.fields(PreTrainedConfig)}
    differences = {}
    for f in dataclasses.fields(ChronosConfig):
        if f.name in lerobot_fields:
            continue
        default = f.default_factory() if f.default is dataclasses.MISSING else f.default
        value = getattr(config, f.name)
        if value != default:
            differences[f.name] = value
    return differences


def _cameras(config: ChronosConfig) -> dict:
    return {k: f.shape for k, f in config.input_features.items() if f.type is FeatureType.VISUAL}


def backbone(config: ChronosConfig) -> str:
    cameras = _cameras(config)
    if not cameras:
        return "none (no camera inputs)"
    weights = (
        "random frozen initialisation (`pretrained_backbone_weights=null`)"
        if config.pretrained_backbone_weights is None
        else f"pretrained weights `{config.pretrained_backbone_weights}`"
    )
    size = "x".join(map(str, config.backbone_image_size))
    views = ", ".join(f"`{k}` {tuple(s)}" for k, s in cameras.items())
    return f"`{config.vision_backbone}`, frozen, {weights}, images resized to {size}; cameras {views}"


def image_features(config: ChronosConfig, cache: FeatureCache | None, dataset_known: bool) -> str:
    if not _cameras(config):
        return "none (no camera inputs)"
    if cache is not None:
        return (
            f"cached: trained on the feature cache (`{CACHE_COMMAND}`) of `{cache.manifest.source_repo_id}`; "
            "deployed on raw camera images"
        )
    if dataset_known:
        return "computed from the decoded camera frames at every training step (no feature cache)"
    return "not known: the checkpoint was pushed without its training dataset, and its config does not record it"


def eval_command(repo_id: str, config: ChronosConfig, dataset_repo_id: str) -> tuple[str, str]:
    """(``lerobot-eval`` command, a sentence about it) for the env of the ALOHA task named in ``dataset_repo_id`` that
    gives the policy's inputs: LeRobot's gym-aloha for the top camera and the joints, else this plugin's
    ``chronos_aloha``; a generic form for any other dataset."""
    base = f"lerobot-eval --policy.path={repo_id}"
    episodes = "--eval.n_episodes=50 --eval.batch_size=5"
    match = ALOHA_REPO.search(dataset_repo_id)
    if match is None:
        return (
            f"{base} --env.type=<env> --env.task=<task> {episodes}",
            "The env must give the policy's inputs (table above). This plugin's envs are `chronos_aloha` (tasks "
            "`transfer_cube`, `insertion`, `put_back`, `put_back_long`, `swap`) and `hidden_goal_maze`.",
        )
    task = match.group(1)
    cameras = _cameras(config)
    env_state = OBS_ENV_STATE in config.input_features
    if task in STOCK_ALOHA_TASKS and list(cameras) == [f"{OBS_IMAGES}.top"] and not env_state:
        return (
            f"{base} --env.type=aloha --env.task={STOCK_ALOHA_TASKS[task]} {episodes} --eval.use_async_envs=false",
            "LeRobot's stock gym-aloha env (the top camera and the joints), in synchronous envs: LeRobot 0.6.1's "
            "async env workers re-make the env without importing gym_aloha (\"Namespace gym_aloha not found\").",
        )
    flags = [f"--env.type=chronos_aloha --env.task={task}"]
    if cameras:
        _, height, width = next(iter(cameras.values()))
        names = ",".join(k.removeprefix(f"{OBS_IMAGES}.") for k in cameras)
        flags.append(f"--env.cameras='[{names}]' --env.observation_height={height} --env.observation_width={width}")
    if not env_state:
        flags.append("--env.environment_state=false")
    return (
        f"{base} {' '.join(flags)} {episodes}",
        "This plugin's ALOHA env, observed as its recorder records the task"
        + (" (with the object poses, which gym-aloha does not give)." if env_state else "."),
    )

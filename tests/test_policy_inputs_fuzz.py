"""Malformed inputs thrown at ``ChronosPolicy.select_action`` / ``predict_action_chunk`` and ``forward``
(hypothesis, derandomised, bounded): each is refused with a ValueError or KeyError whose message names the key and
the expected form, and a refused call changes nothing: the accepted calls of the same episode give, bit for bit, the
actions of a twin policy that only ever saw those calls (same weights, same seed, same noise).

Accepted on purpose: keys the policy does not use (LeRobot batches carry ``task``, ``index``, other cameras),
camera images of any size H, W >= 1 (the backbone resizes them), and finite vectors of any size until float32
overflows inside the state token (each encoder ends in a LayerNorm, so a large value saturates its descriptor).
In training, the padded frames of the episode window are never tokenized (only NaN/inf there is refused), and
actions are targets, not tokens: a huge finite action is trained on as it is.
"""

import copy
from typing import NamedTuple

import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st
from lerobot.configs.types import FeatureType, PolicyFeature
from lerobot.utils.constants import ACTION, OBS_STATE

from lerobot_chronos.configuration_chronos import ChronosConfig
from lerobot_chronos.modeling_chronos import ACTION_IS_PAD, ChronosPolicy
from tests.conftest import TINY

CAMERA = "observation.images.top"
STATE_DIM, ACTION_DIM, IMAGE_SHAPE = 3, 3, (3, 32, 32)
EPISODE = 6  # max_episode_length: a training window holds 2 * 6 frames
FUZZ = dict(derandomize=True, database=None, deadline=None)
STATE_FORM = "with trailing shape (3,)"

# Kinds of malformed call; each also exists for ``forward`` except the rollout-only ones.
OBSERVATION_KINDS = [
    "missing", "non_tensor", "dtype", "rank", "trailing", "channel_last", "empty_image", "nonfinite", "huge",
    "image_range", "empty_batch", "batch_mismatch",
]
ROLLOUT_KINDS = ["batch_change", "bad_noise"]
ACCEPTED_KINDS = ["valid", "extra_keys", "large_finite"]


def make_policy(**overrides) -> ChronosPolicy:
    torch.manual_seed(0)
    config = ChronosConfig(
        **{**TINY, "max_episode_length": EPISODE, "standardize_image_features": False, **overrides},  # raw images, no cache
        input_features={
            OBS_STATE: PolicyFeature(FeatureType.STATE, (STATE_DIM,)),
            CAMERA: PolicyFeature(FeatureType.VISUAL, IMAGE_SHAPE),
        },
        output_features={ACTION: PolicyFeature(FeatureType.ACTION, (ACTION_DIM,))},
    )
    return ChronosPolicy(config)


@pytest.fixture(scope="module", autouse=True)
def one_thread():
    """Hundreds of small calls: one thread, as the benchmarks' default, is several times faster on a shared CPU."""
    before = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(before)


@pytest.fixture(scope="module")
def policies() -> dict[str, tuple[ChronosPolicy, ChronosPolicy]]:
    """(policy, twin with the same weights) for both kinds of rollout state: a temporal ensemble (the default)
    and an action queue."""
    pairs = {}
    for mode, overrides in {"ensemble": {}, "queue": {"temporal_ensemble_coeff": None, "n_action_steps": 2}}.items():
        policy = make_policy(**overrides).eval()
        pairs[mode] = (policy, copy.deepcopy(policy))
    return pairs


@pytest.fixture(scope="module")
def trainer() -> ChronosPolicy:
    return make_policy().train()


class Refusal(NamedTuple):
    """A malformed call and what its error must say."""

    batch: dict
    noise: torch.Tensor
    error: type[Exception]
    names: str  # the key (or argument) the message names
    expects: str  # the expected form the message states


def corrupt(kind: str, batch: dict, noise: torch.Tensor, leading_dims: int, data) -> Refusal:
    """``batch`` (and ``noise``) made malformed in the way ``kind`` says, with parameters drawn from ``data``."""
    # Actions are not tokenized: a huge finite action makes a huge loss, not an overflowed state token.
    keys = [OBS_STATE, CAMERA] + ([ACTION] if leading_dims == 2 and kind != "huge" else [])
    key = data.draw(st.sampled_from(keys), label="key")
    value, image = batch[key], key == CAMERA
    bad = dict(batch)
    layout = "(B, T, " if leading_dims == 2 else "(B, "

    def refused(new_value, expects: str, error=ValueError) -> Refusal:
        bad[key] = new_value
        return Refusal(bad, noise, error, f"`{key}`", expects)

    if kind == "missing":
        del bad[key]
        return Refusal(bad, noise, KeyError, repr(key), "expects the features")
    if kind == "non_tensor":
        convert = data.draw(st.sampled_from(["numpy", "list"]), label="container")
        return refused(value.numpy() if convert == "numpy" else value.tolist(), f"expected a torch.Tensor {layout}")
    if kind == "dtype":
        dtypes = [torch.uint8, torch.int32, torch.int64, torch.bool, torch.float16, torch.bfloat16, torch.float64]
        dtype = data.draw(st.sampled_from(dtypes), label="dtype")
        if image and not dtype.is_floating_point:
            return refused((value * 255).to(dtype), "expected float images in [0, 1]")
        return refused(value.to(dtype), "expected torch.float32")
    if kind == "rank":
        if data.draw(st.booleans(), label="drop a dim"):
            new_value = value[0]
        else:
            new_value = value.unsqueeze(data.draw(st.integers(0, value.dim()), label="new dim"))
        return refused(new_value, f"expected {layout}3, H, W)" if image else STATE_FORM)
    if kind == "trailing":
        size = data.draw(st.sampled_from([1, 2, 4]), label="size")
        channel = -3 if image else -1  # the image's channels, the vector's only dim
        new_value = value.narrow(channel, 0, 1).repeat_interleave(size, dim=channel)
        return refused(new_value, "3 channels first" if image else STATE_FORM)
    if kind == "channel_last":
        bad[CAMERA] = batch[CAMERA].movedim(-3, -1).contiguous()  # (..., H, W, 3)
        return Refusal(bad, noise, ValueError, f"`{CAMERA}`", "channel-last (HWC): permute it to CHW")
    if kind == "empty_image":
        bad[CAMERA] = batch[CAMERA][..., : data.draw(st.sampled_from([0, 1]), label="h"), :0]
        return Refusal(bad, noise, ValueError, f"`{CAMERA}`", "with H, W >= 1")
    if kind == "nonfinite":
        new_value = value.clone()
        new_value.view(-1)[data.draw(st.integers(0, value.numel() - 1), label="at")] = data.draw(
            st.sampled_from([float("nan"), float("inf"), float("-inf")]), label="value"
        )
        return refused(new_value, "contains NaN or inf values")
    if kind == "huge":
        new_value = value.clone()
        # In training, in the first sample's first episode frame: the padded frames around it are never tokenized.
        frame = new_value[0, EPISODE] if leading_dims == 2 else new_value[0]
        frame.view(-1)[data.draw(st.integers(0, frame.numel() - 1), label="at")] = data.draw(
            st.sampled_from([1e30, -1e30, 3.4e38, -3.4e38]), label="value"
        )
        # A camera must be in [0, 1]; a vector's 1e30 overflows the squares of LayerNorm's variance (float32 < 3.4e38).
        return refused(new_value, "expected float images in [0, 1]" if image else "overflows float32 in the state token")
    if kind == "image_range":
        scale = data.draw(st.sampled_from([255.0, -1.0, 1.5]), label="scale")
        bad[CAMERA] = batch[CAMERA] * scale + (0.01 if scale > 1 else 0.0)
        return Refusal(bad, noise, ValueError, f"`{CAMERA}`", "expected float images in [0, 1]")
    if kind == "empty_batch":
        return Refusal({k: v[:0] for k, v in batch.items()}, noise[:0], ValueError, "`", "an empty batch")
    if kind == "batch_mismatch":
        return refused(torch.cat([value, value[:1]]), "every input must have the same batch")
    if kind == "bad_noise":
        flaw = data.draw(st.sampled_from(["shape", "dtype", "nan"]), label="flaw")
        bad_noise = {"shape": noise[..., :1], "dtype": noise.double(), "nan": noise * float("nan")}[flaw]
        expects = "NaN or inf" if flaw == "nan" else "expected a torch.float32 tensor"
        return Refusal(batch, bad_noise, ValueError, "`noise`", expects)
    raise AssertionError(kind)


def observation(generator: torch.Generator, batch_size: int) -> dict:
    return {
        OBS_STATE: torch.randn(batch_size, STATE_DIM, generator=generator),
        CAMERA: torch.rand(batch_size, *IMAGE_SHAPE, generator=generator),
    }


def assert_refused(call, refusal: Refusal) -> None:
    with pytest.raises((ValueError, KeyError)) as caught:
        call(refusal.batch, noise=refusal.noise)
    message = str(caught.value)
    assert caught.type is refusal.error, message
    assert refusal.names in message and refusal.expects in message, message


@pytest.mark.parametrize("malformed", OBSERVATION_KINDS + ROLLOUT_KINDS)
@settings(max_examples=8, **FUZZ)
@given(data=st.data())
def test_malformed_observations_are_refused_and_leave_the_rollout_unchanged(policies, malformed, data):
    """An episode of calls, one of them of kind ``malformed`` (after a valid call for ``batch_change``), the others
    of any kind, ending with a valid call."""
    mode = data.draw(st.sampled_from(sorted(policies)), label="rollout state")
    method = data.draw(st.sampled_from(["select_action", "predict_action_chunk"]), label="method")
    batch_size = data.draw(st.integers(1, 3), label="batch size")
    kinds = data.draw(
        st.lists(st.sampled_from(OBSERVATION_KINDS + ROLLOUT_KINDS + ACCEPTED_KINDS), max_size=4), label="calls"
    )
    kinds.insert(data.draw(st.integers(0, len(kinds)), label="position"), malformed)
    kinds = (["valid"] if malformed == "batch_change" else []) + kinds + ["valid"]
    generator = torch.Generator().manual_seed(data.draw(st.integers(0, 2**16), label="seed"))
    policy, twin = policies[mode]

    policy.reset()
    torch.manual_seed(1)  # the AR(2) latent's first draw (eq. latent_ar2)
    accepted, actions, started = [], [], False
    for kind in kinds:
        batch = observation(generator, batch_size)
        noise = torch.randn(batch_size, policy.config.chunk_size, ACTION_DIM, generator=generator)
        if kind == "batch_change" and started:  # before the first accepted call, any batch size starts the rollout
            resized = observation(generator, batch_size + 1)
            assert_refused(getattr(policy, method), Refusal(resized, noise, ValueError, "Batch size changed", "reset()"))
        elif kind in OBSERVATION_KINDS or kind == "bad_noise":
            assert_refused(getattr(policy, method), corrupt(kind, batch, noise, leading_dims=1, data=data))
        else:
            if kind == "large_finite":  # accepted, or refused as a float32 overflow
                exponent = data.draw(st.floats(3.0, 29.0), label="exponent")
                batch[OBS_STATE][0, data.draw(st.integers(0, STATE_DIM - 1), label="at")] = 10.0**exponent
            given_batch = dict(batch)
            if kind == "extra_keys":  # the twin gets the batch without them
                given_batch |= {
                    "task": ["pick"] * batch_size,
                    "index": torch.arange(batch_size),
                    "observation.images.wrist": 5 * batch[CAMERA],
                }
            try:
                action = getattr(policy, method)(given_batch, noise=noise)
            except ValueError as error:  # the only refusal allowed for finite values: float32 overflow, named
                assert kind == "large_finite" and f"`{OBS_STATE}` overflows float32 in" in str(error), str(error)
                continue
            assert bool(torch.isfinite(action).all())
            accepted.append((batch, noise))
            actions.append(action)
            started = True

    twin.reset()
    torch.manual_seed(1)
    for (batch, noise), action in zip(accepted, actions, strict=True):
        torch.testing.assert_close(getattr(twin, method)(batch, noise=noise), action, rtol=0, atol=0)


def training_batch(generator: torch.Generator, lengths: list[int]) -> dict:
    """A whole-episode window per sample (as ``episodes_from_windows`` expects): episode frames at t >= EPISODE."""
    batch_size, window = len(lengths), 2 * EPISODE
    is_pad = torch.ones(batch_size, window, dtype=torch.bool)
    for row, length in enumerate(lengths):
        is_pad[row, EPISODE : EPISODE + length] = False
    return {
        OBS_STATE: torch.randn(batch_size, window, STATE_DIM, generator=generator),
        CAMERA: torch.rand(batch_size, window, *IMAGE_SHAPE, generator=generator),
        ACTION: torch.randn(batch_size, window, ACTION_DIM, generator=generator),
        ACTION_IS_PAD: is_pad,
        "task": ["pick"] * batch_size,
        "index": torch.arange(batch_size),
    }


@pytest.mark.parametrize("kind", OBSERVATION_KINDS + ["time_mismatch", "is_pad_shape"])
@settings(max_examples=12, **FUZZ)
@given(data=st.data())
def test_malformed_training_batches_are_refused(trainer, kind, data):
    lengths = data.draw(st.lists(st.integers(1, EPISODE), min_size=1, max_size=2), label="episode lengths")
    batch = training_batch(torch.Generator().manual_seed(data.draw(st.integers(0, 2**16), label="seed")), lengths)
    if kind == "time_mismatch":
        key = data.draw(st.sampled_from([OBS_STATE, CAMERA, ACTION]), label="key")
        refusal = Refusal({**batch, key: batch[key][:, :-1]}, None, ValueError, "`", "batch and time dimensions (B, T)")
    elif kind == "is_pad_shape":
        is_pad = batch[ACTION_IS_PAD]
        shapes = [is_pad[:, :-2], is_pad[:, None]] + ([is_pad[:1]] if len(lengths) > 1 else [])
        refusal = Refusal(
            {**batch, ACTION_IS_PAD: data.draw(st.sampled_from(shapes), label="is_pad")},
            None, ValueError, f"`{ACTION_IS_PAD}`", "expected (B, 2 * max_episode_length)",
        )
    else:
        refusal = corrupt(kind, batch, torch.zeros(0), leading_dims=2, data=data)
    rng = torch.get_rng_state()
    with pytest.raises((ValueError, KeyError)) as caught:
        trainer.forward(refusal.batch)
    message = str(caught.value)
    assert caught.type is refusal.error and refusal.names in message and refusal.expects in message, message
    assert torch.equal(torch.get_rng_state(), rng)  # refused before any sampling: the training stream is unchanged


def test_the_valid_training_batch_of_the_fuzz_is_accepted(trainer):
    """The fuzz above corrupts this batch; as it is, it trains."""
    loss, _ = trainer.forward(training_batch(torch.Generator().manual_seed(0), [6, 3]))
    assert torch.isfinite(loss)


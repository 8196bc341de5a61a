"""What a run will hold in memory, estimated from its config before anything is built, and the
refusal of a run that would not fit the machine."""

from __future__ import annotations

import inspect
import itertools
import math
import os
import pickle
from dataclasses import dataclass
from pathlib import Path

import gymnasium
import numpy as np
import torch

from hdreprel.agents import LiftedOption
from hdreprel.agents.inputs import input_selection
from hdreprel.config import SB3_AGENTS, TrainConfig
from hdreprel.errors import ConfigError
from hdreprel.knowledge import load_domain
from hdreprel.learning.nets import QNetwork
from hdreprel.runs.build import make_env
from hdreprel.text import counted

PARAMETER_BYTES = {"float32": 24, "bfloat16": 30}
"""Bytes a learner holds at most per network parameter, by update dtype: the online and the
target network's float32 values, the gradient and Adam's two moments (20), and one more copy
while Adam's moments are first gathered into flat tensors (4; measured: 6.2 float32 copies at
the peak of a 200x200 image's first updates); bfloat16 updates add bfloat16 copies of both
networks and of the gradient (6)."""
SB3_PARAMETER_BYTES = {"sb3-dqn": 20, "sb3-ppo": 16}
"""The same for SB3's models (float32): DQN's Q-network and its target, the gradient and Adam's
moments (20); PPO's one actor-critic, its gradient and Adam's moments (16)."""
SB3_CHECKPOINT_COPIES = 5.5
"""Bytes a checkpoint of an SB3 DQN holds at once per byte of its replay buffer, which SB3's
``save_replay_buffer`` pickles at its whole capacity, filled or not: the pickle, its bytes,
torch.save's stream and the file's bytes (measured: 5.3, ``SB3Agent.state_dict`` then
``torch.save``)."""
ENV_BYTES_PER_PICKLED_BYTE = 2
"""An environment's memory per byte of its pickle (measured: 1.7 for Craftworld's)."""
FLOAT_BYTES = 4
"""Bytes of a float32: a batch's images and vectors, and every activation of a float32 update."""


@dataclass(frozen=True)
class NetworkSize:
    """What a ``QNetwork`` of a config holds and what one state takes through it, read off the
    network itself (``hdreprel.learning.nets``), built on the meta device: no memory of its
    size is allocated."""

    parameters: int
    """Its parameters, counted."""
    helpers: int
    """Bytes of its conv layers' index tensors (``_MatmulConv``'s buffers)."""
    bands: int
    """Floats of the band matrices one pass gathers from the conv weights, whatever the batch."""
    taped: int
    """Floats one state leaves on a ``forward_taped`` tape: each conv layer's patch rows and
    output, the MLP's input and hidden outputs, the Q-values."""
    features: int
    """The MLP's input width: the image's embedding and the vector."""
    first_patches: int
    """Of those, the first conv layer's patch rows, which the target pass reuses."""
    backward: int
    """Floats one state's hand-written backward holds at its largest conv layer: the ReLU's
    gradient, and after the first layer the patches' gradient and the input's."""


def network_size(
    image: tuple[int, int, int] | None,
    vector: int,
    actions: int,
    hidden: tuple[int, ...],
    channels: tuple[int, ...],
    kernel: int = 4,
) -> NetworkSize:
    """The ``NetworkSize`` of ``QNetwork(image, vector, actions, hidden, channels, kernel)``."""
    with torch.device("meta"):
        net = QNetwork(image, vector, actions, hidden, channels, kernel)
    parameters = sum(p.numel() for p in net.parameters())
    helpers = sum(b.numel() * b.element_size() for b in net.buffers())
    bands = taped = first = backward = 0
    if net.encoder is not None:
        for i, (_, plan) in enumerate(net.encoder.layers):
            patches = plan.rows_per_image * plan.patch_size
            out = plan.rows_per_image * plan.band_shape[1]
            bands += plan.band_shape[0] * plan.band_shape[1]
            taped += patches + out
            first = first or patches
            backward = max(backward, out + (patches + plan.image_size if i else 0))
    widths = (net.embedding_dim + vector, *hidden, actions)
    return NetworkSize(parameters, helpers, bands, taped + sum(widths), widths[0], first, backward)


def memory_estimate(config: TrainConfig) -> int:
    """The bytes a run of ``config`` comes to hold at most (the sum of ``memory_parts``)."""
    return sum(memory_parts(config).values())


def memory_parts(config: TrainConfig) -> dict[str, int]:
    """What a run of ``config`` comes to hold at most, in bytes, part by part: its replay
    buffers full (one per learner: each lifted option's, or the baseline's one), the grounding
    network's examples, each learner's networks with their gradients, Adam's moments and the
    conv layers' index tensors, one update's batch through the largest network (the taped
    passes over the states and the next states, the target's, the backward), an evaluation's
    pass over its episodes, and the environments (one to train in, one per evaluation
    episode). An sb3-* agent's parts are SB3's (``_sb3_parts``).

    It makes one environment for its shapes and reads the domain file for the options and
    their latent literals; it allocates nothing of those sizes (the networks are built on
    the meta device). An option's vector is counted at its largest: the latent readings, the
    whole object vector and, with argument marks, as many marks again; its image where its
    selection gives it one (with ``abstraction`` full, every option's, as its every latent
    reading).
    """
    env = make_env(config)
    try:
        env.reset(seed=config.run.seed)
        env_bytes = len(pickle.dumps(env)) * ENV_BYTES_PER_PICKLED_BYTE
        space = env.observation_space
        assert isinstance(space, gymnasium.spaces.Dict)
        assert isinstance(env.action_space, gymnasium.spaces.Discrete)
        image = tuple(int(n) for n in space["image"].shape or ())
        objects = int((space["objects"].shape or (0,))[0])
        actions = int(env.action_space.n)
        observation_bytes = sum(
            np.dtype(s.dtype).itemsize * math.prod(s.shape or ()) for s in space.values()
        )
    finally:
        env.close()
    environments = (config.run.eval_episodes + 1) * env_bytes
    c, h, w = image  # the contract: (C, H, W)
    if config.run.agent in SB3_AGENTS:
        return {
            **_sb3_parts(config, (c, h, w), objects, actions, observation_bytes),
            "environments": environments,
        }
    learner = config.learner
    agent = config.agent
    domain = None
    if config.run.agent == "hdreprel" or agent.ground_latents:
        domain = load_domain(config.run.domain)
    scales = () if domain is None or not agent.ground_latents else (
        tuple(f.scale for f in domain.latent_layout().fields)
    )  # fmt: skip
    latent = 2 * sum(scales)
    if config.run.agent != "hdreprel":  # one network on the image and the whole vector
        shapes = [(True, objects + latent)]
    else:
        assert domain is not None
        marks = objects if agent.argument_marks else 0
        selection = input_selection(agent.abstraction, domain, domain.default_slots)
        shapes = []
        for lifted in map(LiftedOption.parse, domain.options):
            sees = selection.sees_image(lifted)
            shapes.append((sees, (latent if sees else 0) + objects + marks))
    masks = actions if agent.target_masks else 0
    low = learner.update_dtype == "bfloat16"
    replay = networks = update = evaluation = 0
    sizes: dict[tuple[bool, int], NetworkSize] = {}
    for sees, vector in shapes:
        pixels = c * h * w if sees else 0
        replay += learner.buffer_size * (2 * pixels + 8 * vector + 20 + masks)
        if (sees, vector) not in sizes:
            sizes[sees, vector] = network_size(
                (c, h, w) if sees else None, vector, actions, learner.hidden, learner.channels,
                learner.kernel,
            )  # fmt: skip
        size = sizes[sees, vector]
        # the online and the target network's index tensors (and their bfloat16 copies')
        networks += size.parameters * PARAMETER_BYTES[learner.update_dtype]
        networks += size.helpers * (4 if low else 2)
        update = max(update, _update_bytes(size, learner.batch_size, pixels + vector, low))
        evaluation = max(evaluation, _pass_bytes(size, config.run.eval_episodes, pixels + vector))
    grounding = 0
    if scales:  # its ring of examples, and one update's pixels through its 3x3 layers
        grounding = learner.buffer_size * (c * h * w + 8 * len(scales))
        grounding += learner.batch_size * h * w * (9 * c + 32 + len(scales)) * 4 * 3
    return {
        "replay buffers": replay,
        "grounding examples": grounding,
        "networks": networks,
        "one update": update,
        "evaluation": evaluation,
        "environments": environments,
    }


def _update_bytes(size: NetworkSize, batch: int, inputs: int, low: bool) -> int:
    """The bytes ``DoubleDQN.update`` holds at once for a ``batch`` through a network of
    ``size`` whose state has ``inputs`` floats: the batch's states and next states, sampled
    and joined; the online network's taped pass over both; the target's over the next states
    (reusing the first patches); the backward of the states; the band matrices of both
    passes. A bfloat16 update holds its activations in half the bytes, its backward's sums
    in float32."""
    activation = 2 if low else FLOAT_BYTES
    taped = 2 * batch * size.taped + batch * (size.taped - size.first_patches)
    return (
        4 * batch * inputs * FLOAT_BYTES
        + (taped + 2 * size.bands) * activation
        + batch * size.backward * FLOAT_BYTES
    )


def _pass_bytes(size: NetworkSize, states: int, inputs: int) -> int:
    """The bytes one forward pass of ``states`` through a network of ``size`` holds: an
    evaluation's, whose episodes run in lockstep, one pass per network for all of them
    (``hdreprel.runs.evaluate``); ``forward`` keeps every layer's patches to the end."""
    return (states * (inputs + size.taped) + size.bands) * FLOAT_BYTES


def _sb3_parts(
    config: TrainConfig,
    image: tuple[int, int, int],
    objects: int,
    actions: int,
    observation_bytes: int,
) -> dict[str, int]:
    """What an sb3-* run holds at most: SB3's DQN replay buffer (``DictReplayBuffer``: each
    observation and next observation as the environment gives it, the action as int64, the
    reward, done and timeout as float32) or PPO's rollout (``DictRolloutBuffer``: ``n_steps``
    observations in float32 and seven float32 per step, flattened into a copy for training),
    the model's networks (``HybridExtractor``: our learners' CNN, joined with the object
    vector, then ``hidden``), one training batch through them under autograd, and a
    checkpoint's copies of DQN's buffer. The sizes are the run's SB3 keywords
    (``sb3_keywords``: ``buffer_size``, ``batch_size``, ``n_steps`` as the ``sb3`` setting
    gives them), which are checked here, so a bad one is refused before any folder is made."""
    from hdreprel.agents.sb3 import ALGORITHMS, sb3_keywords  # SB3 is imported for its runs only

    keywords = sb3_keywords(config)
    defaults = inspect.signature(ALGORITHMS[config.run.agent].__init__).parameters
    setting = {k: keywords.get(k, p.default) for k, p in defaults.items()}
    hidden = tuple(config.learner.hidden)
    size = network_size(image, objects, actions, hidden, tuple(config.learner.channels))
    inputs = math.prod(image) + objects
    batch = int(setting["batch_size"])
    if config.run.agent == "sb3-dqn":
        buffer = int(setting["buffer_size"]) * (2 * observation_bytes + 8 + 3 * FLOAT_BYTES)
        networks = size.parameters * SB3_PARAMETER_BYTES["sb3-dqn"] + 2 * size.helpers
        passes, checkpoint = 3, round(SB3_CHECKPOINT_COPIES * buffer)  # online, target, backward
    else:
        buffer = 2 * int(setting["n_steps"]) * (inputs + 7) * FLOAT_BYTES
        # the Q-network's shape is PPO's encoder, policy MLP and action head; then its value
        # MLP and head beside the policy's
        parameters = size.parameters + _mlp_parameters((size.features, *hidden, 1))
        networks = parameters * SB3_PARAMETER_BYTES["sb3-ppo"] + size.helpers
        passes, checkpoint = 2, 0  # the minibatch forward and its backward
    update = batch * (2 * inputs + passes * size.taped) * FLOAT_BYTES + passes * size.bands * 4
    evaluation = _pass_bytes(size, config.run.eval_episodes, inputs)
    return {"replay buffers": buffer, "networks": networks, "one update": update,
            "evaluation": evaluation, "checkpoint": checkpoint}  # fmt: skip


def _mlp_parameters(widths: tuple[int, ...]) -> int:
    """The parameters of linear layers of ``widths`` (input first, output last)."""
    return sum((a + 1) * b for a, b in itertools.pairwise(widths))


def machine_memory() -> int:
    """The bytes of memory this machine has: its physical memory, or its cgroup's limit where
    that is lower."""
    total = os.sysconf("SC_PHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
    for limit in ("/sys/fs/cgroup/memory.max", "/sys/fs/cgroup/memory/memory.limit_in_bytes"):
        try:
            text = Path(limit).read_text().strip()
        except OSError:
            continue
        if text.isdigit():
            total = min(total, int(text))
    return total


def machine_cpus() -> int:
    """The CPUs this process may run on (its affinity, which a container or ``taskset``
    narrows)."""
    return len(os.sched_getaffinity(0))


def check_memory(config: TrainConfig) -> None:
    """Refuse (ValueError) a run of ``config`` that would not fit this machine: more
    ``threads`` than its CPUs, or a ``memory_estimate`` beyond ``machine_memory`` (naming the
    config fields behind the largest parts). An sb3-* run's SB3 keywords are checked first
    (a ConfigError naming the one at fault)."""
    cpus = machine_cpus()
    if config.run.threads > cpus:
        raise ConfigError(
            "threads",
            f"config threads={config.run.threads} is more than this machine's "
            f"{counted(cpus, 'CPU')}",
        )
    parts = memory_parts(config)
    need, have = sum(parts.values()), machine_memory()
    if need <= have:
        return
    fields = _fields(config)
    large = [p for p in sorted(parts, key=parts.__getitem__, reverse=True) if parts[p]][:2]
    shown = "; ".join(f"{p} {format_bytes(parts[p])} for {fields[p]}" for p in large)
    raise ValueError(
        f"config: a run would need about {format_bytes(need)} of memory, more than this "
        f"machine's {format_bytes(have)}: {shown}"
    )


def _fields(config: TrainConfig) -> dict[str, str]:
    """The config fields (or SB3 keywords) behind each part of ``memory_parts``."""
    learner = config.learner
    if config.run.agent in SB3_AGENTS:
        from hdreprel.agents.sb3 import sb3_keywords

        given = sb3_keywords(config)
        sizes = ("buffer_size",) if config.run.agent == "sb3-dqn" else ("n_steps",)
        buffer = ", ".join(f"{k}={given[k]}" for k in sizes if k in given) or f"SB3's {sizes[0]}"
        batch = f"batch_size={given['batch_size']}" if "batch_size" in given else "SB3's batch_size"
    else:
        buffer, batch = f"buffer_size={learner.buffer_size}", f"batch_size={learner.batch_size}"
    return {
        "replay buffers": buffer,
        "grounding examples": f"buffer_size={learner.buffer_size}",
        "networks": f"hidden={learner.hidden}, channels={learner.channels}",
        "one update": batch,
        "evaluation": f"eval_episodes={config.run.eval_episodes}",
        "checkpoint": buffer,
        "environments": f"eval_episodes={config.run.eval_episodes}",
    }


def format_bytes(n: float) -> str:
    """``n`` bytes in binary units: 512 B, 23.5 GiB, 56.8 PiB."""
    for unit in ("B", "KiB", "MiB", "GiB", "TiB", "PiB"):
        if n < 1024 or unit == "PiB":
            return f"{n:.0f} {unit}" if unit == "B" else f"{n:.1f} {unit}"
        n /= 1024
    raise AssertionError("unreachable")

"""What a run will hold in memory, estimated from its config before anything is built, and the
refusal of a run that would not fit the machine."""

from __future__ import annotations

import os
import pickle
from pathlib import Path

import gymnasium

from hdreprel.agents import LiftedOption
from hdreprel.agents.inputs import input_selection
from hdreprel.config import TrainConfig
from hdreprel.knowledge import load_domain
from hdreprel.runs.build import make_env

PARAMETER_BYTES = {"float32": 20, "bfloat16": 26}
"""Bytes a learner holds per network parameter, by update dtype: the online and the target
network's float32 values, the gradient and Adam's two moments (20); bfloat16 updates add
bfloat16 copies of both networks and of the gradient (6)."""
UPDATE_PASSES = 4
"""Passes of a batch through a network in one update, for the activations it holds: the online
network on the states and on the next states, the target on the next states, the backward."""
ENV_BYTES_PER_PICKLED_BYTE = 2
"""An environment's memory per byte of its pickle (measured: 1.7 for Craftworld's)."""


def memory_estimate(config: TrainConfig) -> int:
    """The bytes a run of ``config`` comes to hold at most (the sum of ``memory_parts``)."""
    return sum(memory_parts(config).values())


def memory_parts(config: TrainConfig) -> dict[str, int]:
    """What a run of ``config`` comes to hold at most, in bytes, part by part: its replay
    buffers full (one per learner: each lifted option's, or the baseline's one), the grounding
    network's examples, each learner's networks with their gradients and Adam's moments, one
    update's batch through the largest network, and the environments (one to train in, one
    per evaluation episode).

    It makes one environment for its shapes and reads the domain file for the options and
    their latent literals; it allocates nothing of those sizes. An option's vector is counted
    at its largest: the latent readings, the whole object vector and, with argument marks, as
    many marks again; its image where its selection gives it one (with ``abstraction`` full,
    every option's, as its every latent reading).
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
    finally:
        env.close()
    c, h, w = image  # the contract: (C, H, W)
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
    replay = networks = update = 0
    for sees, vector in shapes:
        pixels = c * h * w if sees else 0
        replay += learner.buffer_size * (2 * pixels + 8 * vector + 20 + masks)
        params, floats = _network_size(config, image if sees else None, vector, actions)
        networks += params * PARAMETER_BYTES[learner.update_dtype]
        update = max(update, learner.batch_size * floats * 4 * UPDATE_PASSES)
    grounding = 0
    if scales:  # its ring of examples, and one update's pixels through its 3x3 layers
        grounding = learner.buffer_size * (c * h * w + 8 * len(scales))
        grounding += learner.batch_size * h * w * (9 * c + 32 + len(scales)) * 4 * 3
    return {
        "replay buffers": replay,
        "grounding examples": grounding,
        "networks": networks,
        "one update": update,
        "environments": (config.run.eval_episodes + 1) * env_bytes,
    }


def _network_size(
    config: TrainConfig, image: tuple[int, ...] | None, vector: int, actions: int
) -> tuple[int, int]:
    """The parameters of a learner's Q-network (``hdreprel.learning.nets.QNetwork``: stride-1 conv
    layers of ``channels``, the MLP of ``hidden``, the head) and the floats one state takes
    through it (the image, each conv layer's patches and output, each layer of the MLP)."""
    learner = config.learner
    params = floats = 0
    width = vector
    if image is not None:
        depth, h, w = image
        k = learner.kernel
        floats += depth * h * w
        for out in learner.channels:
            h, w = max(h - k + 1, 0), max(w - k + 1, 0)
            params += out * (depth * k * k + 1)
            floats += h * w * (depth * k * k + out)
            depth = out
        width += depth * h * w
    for units in (*learner.hidden, actions):
        params += (width + 1) * units
        floats += units
        width = units
    return params, floats + vector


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


def check_memory(config: TrainConfig) -> None:
    """Refuse (ValueError, naming the config fields behind the largest parts) a run of
    ``config`` whose ``memory_estimate`` exceeds ``machine_memory``."""
    parts = memory_parts(config)
    need, have = sum(parts.values()), machine_memory()
    if need <= have:
        return
    learner = config.learner
    fields = {
        "replay buffers": f"buffer_size={learner.buffer_size}",
        "grounding examples": f"buffer_size={learner.buffer_size}",
        "networks": f"hidden={learner.hidden}, channels={learner.channels}",
        "one update": f"batch_size={learner.batch_size}",
        "environments": f"eval_episodes={config.run.eval_episodes}",
    }
    large = [p for p in sorted(parts, key=parts.__getitem__, reverse=True) if parts[p]][:2]
    shown = "; ".join(f"{p} {format_bytes(parts[p])} for {fields[p]}" for p in large)
    raise ValueError(
        f"config: a run would need about {format_bytes(need)} of memory, more than this "
        f"machine's {format_bytes(have)}: {shown}"
    )


def format_bytes(n: float) -> str:
    """``n`` bytes in binary units: 512 B, 23.5 GiB, 56.8 PiB."""
    for unit in ("B", "KiB", "MiB", "GiB", "TiB", "PiB"):
        if n < 1024 or unit == "PiB":
            return f"{n:.0f} {unit}" if unit == "B" else f"{n:.1f} {unit}"
        n /= 1024
    raise AssertionError("unreachable")

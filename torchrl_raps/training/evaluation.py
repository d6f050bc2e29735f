"""Evaluation shared by the recipes: the deterministic policy's success rate, primitive usage, and
videos with the chosen primitive and its arguments drawn on every frame (the paper's Fig. 2)."""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase
from torchrl.envs import EnvBase, ExplorationType, set_exploration_type

from torchrl_raps.envs import primitive_transform_of
from torchrl_raps.primitives import PrimitiveLibrary

__all__ = [
    "EvalResult",
    "evaluate",
    "repeats_itself",
    "annotate_frame",
    "save_video",
    "describe_action",
    "primitive_usage",
]


def primitive_usage(counts: Counter | dict[str, int], prefix: str) -> dict[str, float]:
    """``{prefix + "primitive_usage/" + name: share of the calls}`` from counts by name."""
    total = max(1, sum(counts.values()))
    return {f"{prefix}primitive_usage/{name}": count / total for name, count in counts.items()}


def count_primitives(library: PrimitiveLibrary, indices: torch.Tensor) -> Counter:
    """Calls per primitive name of a batch's ``("next", "primitive")`` (resets, -1, are not calls).

    Every name of the library is present, unused ones at 0, so each logged usage curve has a point
    at every batch.
    """
    counts = Counter({name: 0 for name in library.names})
    counts.update(library.names[i] for i in indices.reshape(-1).tolist() if i >= 0)
    return counts


@dataclass
class EvalResult:
    """What one evaluation measured: ``success_rate`` and ``mean_return`` are over the
    ``episodes`` it ran (one, when the others would have repeated it: see :func:`evaluate`)."""

    success_rate: float
    mean_return: float
    episodes: int
    primitive_counts: dict[str, int] = field(default_factory=dict)
    frames: list[np.ndarray] = field(default_factory=list)
    #: distinct primitives an episode called, averaged over the episodes (the paper: 2.69 of a
    #: Kitchen policy's 5 calls); ``None`` for a raw-action env
    distinct_primitives: float | None = None

    def metrics(self, prefix: str = "eval/") -> dict[str, float]:
        out = {f"{prefix}success_rate": self.success_rate, f"{prefix}return": self.mean_return}
        if self.distinct_primitives is not None:
            out[f"{prefix}distinct_primitives"] = self.distinct_primitives
        return {**out, **primitive_usage(self.primitive_counts, prefix)}

    def summary(self) -> dict:
        """What a run's ``summary.json`` keeps of its last evaluation: the success rate, and for
        RAPS the policy's calls per primitive and its distinct primitives per episode."""
        out: dict = {"success_rate": self.success_rate}
        if self.distinct_primitives is not None:
            out.update(
                distinct_primitives=self.distinct_primitives,
                primitive_counts=self.primitive_counts,
            )
        return out


def describe_action(library: PrimitiveLibrary | None, action: torch.Tensor) -> str:
    """``"lift(z=+0.120)"`` for a flat hybrid action; ``"raw [..]"`` for a raw one."""
    if library is None:
        return "raw [" + ", ".join(f"{a:+.2f}" for a in action.tolist()) + "]"
    if isinstance(action, TensorDictBase):
        decision = library.decode_composite(action["primitive"], action["args"])
    else:
        decision = library.decode(action)
    args = ", ".join(
        f"{n}={v:+.3f}" for n, v in zip(decision.primitive.arg_names, decision.physical_args)
    )
    return f"{decision.name}({args})"


def annotate_frame(frame: np.ndarray, text: str, scale: int = 4) -> np.ndarray:
    """Upscale an ``(H, W, 3)`` or ``(3, H, W)`` uint8 frame; write ``text`` at its bottom left."""
    from PIL import Image, ImageDraw

    if frame.shape[0] == 3 and frame.shape[-1] != 3:
        frame = np.transpose(frame, (1, 2, 0))
    image = Image.fromarray(np.ascontiguousarray(frame)).resize(
        (frame.shape[1] * scale, frame.shape[0] * scale), Image.NEAREST
    )
    draw = ImageDraw.Draw(image)
    x, y = 4, image.height - 14 * (text.count("\n") + 1) - 4
    draw.rectangle([0, y - 2, image.width, image.height], fill=(0, 0, 0))
    draw.multiline_text((x, y), text, fill=(255, 255, 255))
    return np.asarray(image)


def save_video(frames: list[np.ndarray], path: str | Path, fps: int = 2) -> Path:
    """Write frames as an animated GIF (no ffmpeg needed)."""
    import imageio

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    imageio.mimsave(path, frames, duration=1.0 / fps, loop=0)
    return path


def repeats_itself(env: EnvBase, policy: TensorDictModuleBase) -> tuple[bool, TensorDictBase]:
    """Whether every episode of ``policy`` on ``env`` is the same one, and a fresh reset.

    It is when two resets give identical observations and the policy, in the current exploration
    mode, gives identical actions on it twice: the simulators here step deterministically from a
    state (MuJoCo, the toy robot), so the episodes that follow are copies. A Metaworld task at a
    seed (its task configuration fixed) is such an env, with the deterministic policy; an env
    that randomizes its reset (Robosuite's object placement) or a policy that samples is not.
    The second reset is returned, to start the first episode from.
    """
    first, second = env.reset(), env.reset()
    observations = list(env.observation_spec.keys(True, True))
    same_reset = all(torch.equal(first[key], second[key]) for key in observations)
    if not same_reset:
        return False, second
    actions = [policy(second.clone())["action"] for _ in range(2)]
    if isinstance(actions[0], TensorDictBase):
        same_action = (actions[0] == actions[1]).all()
    else:
        same_action = torch.equal(actions[0], actions[1])
    return bool(same_action), second


def evaluate(
    env: EnvBase,
    policy: TensorDictModuleBase,
    *,
    episodes: int,
    max_steps: int,
    record_frames: bool = False,
    library: PrimitiveLibrary | None = None,
    skip_repeats: bool = True,
) -> EvalResult:
    """Roll the deterministic policy out for ``episodes`` episodes, or once when they would all
    be the same episode (``skip_repeats``, see :func:`repeats_itself`).

    The success rate stays a fraction over the episodes evaluated (:attr:`EvalResult.episodes`):
    one episode's success, when its ``episodes - 1`` copies were skipped.
    Success is the episode's ``"success"`` at any step (a task achieved mid-primitive counts).
    With ``record_frames`` the env must write ``"video_frame"`` (``make_env(video_size=...)``: a
    viewing size apart from the policy's input) or ``"pixels"``; each frame gets the action taken
    from it written on it.

    ``library`` (the one the env was built with) names the primitives counted and written on the
    frames; by default it is the env's own (:func:`~torchrl_raps.envs.primitive_transform_of`),
    none for a raw-action env.
    """
    if library is None:
        try:
            library = primitive_transform_of(env).library
        except ValueError:  # a raw-action env: no primitive to count or caption
            library = None
    successes, returns, counts, frames, distinct = [], [], Counter(), [], []
    with set_exploration_type(ExplorationType.DETERMINISTIC), torch.no_grad():
        start = None
        if skip_repeats and episodes > 1:
            repeats, start = repeats_itself(env, policy)
            episodes = 1 if repeats else episodes
        for episode in range(episodes):
            rollout = env.rollout(
                max_steps,
                policy,
                break_when_any_done=True,
                auto_cast_to_device=True,
                # the first episode starts from repeats_itself's reset
                auto_reset=start is None or episode > 0,
                tensordict=start if episode == 0 else None,
            )
            success = (
                rollout["next", "success"] if ("next", "success") in rollout.keys(True) else None
            )
            successes.append(bool(success.any()) if success is not None else False)
            returns.append(float(rollout["next", "reward"].sum()))
            if library is not None:
                episode_counts = count_primitives(library, rollout["next", "primitive"])
                counts.update(episode_counts)
                distinct.append(sum(n > 0 for n in episode_counts.values()))
            if record_frames and episode == 0:
                key = "video_frame" if "video_frame" in rollout.keys() else "pixels"
                for t in range(rollout.shape[0]):
                    text = f"t={t} {describe_action(library, rollout['action'][t])}"
                    frames.append(annotate_frame(rollout[key][t].cpu().numpy(), text))
                final = rollout["next", key][-1].cpu().numpy()
                frames.append(annotate_frame(final, f"end: success={successes[-1]}"))
    return EvalResult(
        success_rate=float(np.mean(successes)),
        mean_return=float(np.mean(returns)),
        episodes=episodes,
        # the primitives it used (those at 0 dropped)
        primitive_counts=dict(+counts),
        frames=frames,
        distinct_primitives=float(np.mean(distinct)) if distinct else None,
    )

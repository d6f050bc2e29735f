"""Hooks for TorchRL's stock trainers (``torchrl.trainers``)."""

from __future__ import annotations

from tensordict import TensorDictBase

__all__ = ["LossHistory"]


class LossHistory:
    """A ``"post_optim_complete_log"`` trainer hook: keeps each batch's average losses.

    The stock trainers average the loss entries over a batch's optimisation steps and hand them to
    this stage; the recipe keeps them to print a summary and to let tests assert that training
    moved the losses.

    Examples:
        >>> history = LossHistory()
        >>> trainer.register_op("post_optim_complete_log", history)  # doctest: +SKIP
    """

    def __init__(self) -> None:
        self.losses: list[dict[str, float]] = []

    def __call__(self, optim_steps: int, average_losses: TensorDictBase | None) -> None:
        if average_losses is not None:
            self.losses.append(
                {
                    key: float(value)
                    for key, value in average_losses.items()
                    if key.startswith("loss_")
                }
            )

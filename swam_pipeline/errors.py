"""Errors that reach the user as one line: what is wrong and where."""

from __future__ import annotations

import math
import os


class InputError(Exception):
    """Bad input: a file or message that cannot be used, with the reason.

    `str(error)` is the whole message a user sees: "<where>: <what is wrong>".
    """

    def __init__(self, where: str | os.PathLike, fault: str):
        self.where = str(where)
        self.fault = fault
        super().__init__(f"{self.where}: {fault}")


class MissingResourceError(Exception):
    """Something the user must supply (a dataset folder, model weights) is not where it is expected."""


class TrainingDiverged(Exception):
    """A loss or gradient became NaN or infinite: training stops before the weights take the step."""


def check_finite_step(step: int, losses: dict, grad_norm: float | None = None) -> None:
    """Raise TrainingDiverged at the first non-finite loss term or gradient norm of `step`, naming it."""
    for name, value in losses.items():
        value = float(value.detach()) if hasattr(value, "detach") else float(value)
        if not math.isfinite(value):
            raise TrainingDiverged(
                f"step {step}: loss term {name!r} is {value}; the weights were not updated and no checkpoint "
                "was written from this step (lower --learning-rate, or check the inputs)"
            )
    if grad_norm is not None and not math.isfinite(grad_norm):
        raise TrainingDiverged(
            f"step {step}: the gradient norm is {grad_norm}; "
            "the weights were not updated and no checkpoint was written from this step (lower --learning-rate, or "
            "check the inputs)"
        )


def is_utf8(name: str) -> bool:
    """Whether a file name (as os gives it, undecodable bytes as surrogates) is valid UTF-8, as names in MCAP must
    be."""
    try:
        name.encode("utf-8")
    except UnicodeEncodeError:
        return False
    return True

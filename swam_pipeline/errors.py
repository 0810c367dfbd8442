"""Errors that reach the user as one line: what is wrong and where."""

from __future__ import annotations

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

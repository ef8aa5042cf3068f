"""Type checks at the public API's boundary: a wrong type is an `ArgumentError` naming the function and
the argument, never a TypeError or AttributeError from deep inside."""
from __future__ import annotations

import os
from pathlib import Path
from typing import Any, Sequence

from .errors import ArgumentError

__all__ = ["require_str", "require_path", "require_sequence", "require_episodes", "require_names", "check_device"]


def _what(value: Any) -> str:
    return type(value).__name__


def require_str(value: Any, name: str, where: str) -> str:
    """`value` if it is a str."""
    if not isinstance(value, str):
        raise ArgumentError(f"{where}: argument {name!r} must be a str, got {_what(value)}")
    return value


def require_path(value: Any, name: str, where: str) -> Path:
    """`value` as a Path if it is a non-empty str or an os.PathLike (not bytes, not a file descriptor)."""
    if not isinstance(value, (str, os.PathLike)) or isinstance(value, bytes):
        raise ArgumentError(f"{where}: argument {name!r} must be a path (str or os.PathLike), got {_what(value)}")
    if not str(value):
        raise ArgumentError(f"{where}: argument {name!r} is an empty path")
    return Path(value)


def require_sequence(value: Any, name: str, where: str, item_types: type | tuple[type, ...],
                     what: str) -> list:
    """`value` as a list if it is a sequence (list, tuple, ...; not a str or a mapping) of `item_types`."""
    if isinstance(value, (str, bytes, dict)) or not isinstance(value, Sequence):
        raise ArgumentError(f"{where}: argument {name!r} must be a sequence of {what}, got {_what(value)}")
    items = list(value)
    for i, x in enumerate(items):
        if not isinstance(x, item_types):
            raise ArgumentError(f"{where}: argument {name!r}[{i}] must be {what}, got {_what(x)}")
    return items


def require_episodes(value: Any, name: str, where: str) -> list:
    """`value` as a list of Episodes."""
    from .data.episodes import Episode

    return require_sequence(value, name, where, Episode, "Episode")


def require_names(value: Any, name: str, where: str) -> tuple[str, ...]:
    """A tuple of str from a sequence of str (a single str is taken as one name)."""
    if isinstance(value, str):
        return (value,)
    return tuple(require_sequence(value, name, where, str, "str"))


def check_device(device: Any) -> str:
    """`device` ("cpu", "cuda", "cuda:N" or a torch.device) as a string torch accepts; ConfigError for
    anything else, and for CUDA where this torch has none."""
    import re

    import torch

    from .errors import ConfigError

    text = str(device) if isinstance(device, torch.device) else device
    if not isinstance(text, str) or not re.fullmatch(r"cpu|cuda(:\d{1,2})?", text):
        raise ConfigError(f"device {device!r}: expected cpu, cuda or cuda:N")
    if text.startswith("cuda"):
        if not torch.cuda.is_available():
            raise ConfigError(f"device {text}: CUDA is not available to this torch (a CPU build, or no GPU)")
        index = int(text.partition(":")[2] or 0)
        if index >= torch.cuda.device_count():
            raise ConfigError(f"device {text}: this machine has {torch.cuda.device_count()} CUDA device(s)")
    return text

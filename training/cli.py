"""Command-line helpers shared by ``cfsr-train`` and ``cfsr-evaluate``: key:value parsing, env ids, errors."""

from __future__ import annotations

import ast
import re
from typing import Any


class CLIError(Exception):
    """A user error reported as ``cfsr-train: error: ...`` with exit status 2 (argparse style)."""


#: YAML's spellings of the Python literals (``inner_clearance:true`` must not be the string "true",
#: which would read as true even when written ``false``).
_YAML_WORDS = {"true": True, "false": False, "null": None, "none": None}


def parse_value(text: str) -> Any:
    """A literal (number, bool, None, list, dict, string in quotes; YAML's ``true``/``false``/``null``
    too) or, failing that, the bare string."""
    if text.strip().lower() in _YAML_WORDS:
        return _YAML_WORDS[text.strip().lower()]
    try:
        return ast.literal_eval(text)
    except (ValueError, SyntaxError):
        return text


def parse_key_values(items: list[str] | None, what: str) -> dict[str, Any]:
    """``["a:1", "b:'x'"]`` → ``{"a": 1, "b": "x"}``; a missing ``:`` is a :class:`CLIError`."""
    out: dict[str, Any] = {}
    for item in items or []:
        key, sep, value = item.partition(":")
        if not sep or not key:
            raise CLIError(f"{what}: expected key:value, got {item!r}")
        out[key] = parse_value(value)
    return out


def env_name(env_id: str) -> str:
    """File-system name of an env id (``CFSR/RandomReach-v0`` → ``CFSR-RandomReach-v0``): its :func:`slug`."""
    return slug(env_id)


def slug(text: str) -> str:
    """``text`` as a file-name part: each run of characters other than letters, digits, ``.``, ``_``, ``-``
    becomes one ``-`` (``CFSR/Reach-v0`` → ``CFSR-Reach-v0``)."""
    return re.sub(r"[^A-Za-z0-9._-]+", "-", text).strip("-")


def valid_env_ids() -> list[str]:
    import gymnasium as gym

    import cfsr_gym  # noqa: F401  (registers the ids)

    return sorted(k for k in gym.registry if k.startswith("CFSR/"))


def check_env_id(env_id: str) -> None:
    ids = valid_env_ids()
    if env_id not in ids:
        raise CLIError(f"unknown env id {env_id!r}; valid: {', '.join(ids)}")

"""Argument checks shared by the planner's command lines (experiment, tables, study).

Numbers use :mod:`mrobot_common.cliargs` (NaN, infinities and out-of-range values are
rejected by name). This module adds the robot model type and the output checks that
must run *before* a long run starts: an output file whose folder is missing or not
writable is a usage error (exit 2) at once, not an I/O error after the whole run.
"""
from __future__ import annotations

import argparse
import os

from mrobot_common import cliargs

from .params import MODELS, model

#: seeds feed numpy's default_rng, which takes non-negative integers only
seed = cliargs.int_range(0, 2**63 - 1)
#: worker processes / Dask workers
jobs = cliargs.int_range(1, 1024)


def model_name(text: str) -> str:
    """A robot model name (aliases accepted); returns the canonical name."""
    try:
        return model(text).name
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"unknown robot model {text!r}; known: {', '.join(MODELS)}") from None


model_name.__name__ = "robot model"


def check_output_file(option: str, path: str | None) -> str | None:
    """Error text when ``path`` cannot be created (missing or read-only folder,
    or a folder in its place), else None."""
    if path is None:
        return None
    if path == "" or os.path.isdir(path):
        return f"{option} {path!r}: is a folder, not a file name"
    parent = os.path.dirname(os.path.abspath(path))
    if not os.path.isdir(parent):
        return f"{option} {path!r}: folder {parent!r} does not exist"
    if not os.access(parent, os.W_OK | os.X_OK):
        return f"{option} {path!r}: folder {parent!r} is not writable"
    if os.path.exists(path) and not os.access(path, os.W_OK):
        return f"{option} {path!r}: file is not writable"
    return None


def check_output_dir(option: str, path: str | None) -> str | None:
    """Error text when folder ``path`` neither exists nor can be created in an
    existing, writable parent; else None."""
    if path is None:
        return None
    if path == "":
        return f"{option}: empty folder name"
    if os.path.exists(path) and not os.path.isdir(path):
        return f"{option} {path!r}: exists and is not a folder"
    if os.path.isdir(path):
        return None if os.access(path, os.W_OK | os.X_OK) else \
            f"{option} {path!r}: folder is not writable"
    parent = os.path.dirname(os.path.abspath(path))
    if not os.path.isdir(parent):
        return f"{option} {path!r}: parent folder {parent!r} does not exist"
    if not os.access(parent, os.W_OK | os.X_OK):
        return f"{option} {path!r}: parent folder {parent!r} is not writable"
    return None


def check_outputs(ap: argparse.ArgumentParser, files=(), dirs=()) -> None:
    """``ap.error`` (exit 2) on the first output that cannot be written.
    ``files``/``dirs``: (option, path) pairs."""
    for option, path in files:
        msg = check_output_file(option, path)
        if msg:
            ap.error(msg)
    for option, path in dirs:
        msg = check_output_dir(option, path)
        if msg:
            ap.error(msg)

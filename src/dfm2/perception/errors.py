"""Errors shared by the encoder backends."""

from __future__ import annotations


class EncoderUnavailableError(RuntimeError):
    """An encoder cannot be built here: a package, checkpoint or hub repository is
    missing. The message names what is missing and how to provide it."""

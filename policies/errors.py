"""The error every policy loader raises: one line, naming the policy or file."""

from __future__ import annotations


class PolicyError(ValueError):
    """A policy name or file cannot be used; the message is one line."""

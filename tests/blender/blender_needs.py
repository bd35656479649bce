"""When a Blender test lacks what it needs (bpy, the msxfer executable): skip, saying so, or fail
in CI's Blender step.

``.ci/run`` runs the Blender tests in a second virtualenv with bpy and sets
``MSXFER_BLENDER_TESTS=1`` there: under CI (``CI=true``) with it set, an absence fails the tests.
Everywhere else, the main suite under CI included (it has no bpy; CI's Blender step runs them),
they skip."""
from __future__ import annotations

import importlib.util
import os

import pytest

HOW = ("the Blender tests run where bpy is installed (pip install bpy==5.0.1, Python 3.11; .ci/run runs "
       "them in a second virtualenv)")


def required() -> bool:
    return os.environ.get("CI", "").lower() == "true" and os.environ.get("MSXFER_BLENDER_TESTS") == "1"


def missing(what: str, module_level: bool = False):
    if required():
        pytest.fail(f"{what}; CI's Blender step (MSXFER_BLENDER_TESTS=1) must have it", pytrace=False)
    pytest.skip(f"{what}; {HOW}", allow_module_level=module_level)


def require_bpy() -> None:
    """At a test module's top: skip (or fail) the whole module where bpy is absent."""
    if importlib.util.find_spec("bpy") is None:
        missing("bpy is not installed in this Python", module_level=True)

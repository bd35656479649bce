"""The checkpoints shipped with msxfer, installed as the package data of ``msxfer.shipped``.

This folder is mapped to the package ``msxfer.shipped`` (``package_dir`` in setup.cfg), so an
editable and a regular install find these files the same way (``msxfer.checkpoint.shipped_dir``).
"""

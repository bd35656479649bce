"""The inference pipeline (filled in below)."""


class TransferError(ValueError):
    """A transfer that cannot be done; the message names the file."""

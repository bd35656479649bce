"""BVH reading and writing, float64, numpy only.

The reader keeps the file's hierarchy text verbatim so that the writer regenerates only the motion
block: names, offsets, channel layout, End Sites, indentation, line endings and the ``Frame Time``
text of the input come back exactly.

What is accepted beyond the strict format: CRLF / CR / mixed line ends, tabs and repeated spaces, a
UTF-8 byte-order mark, scientific notation, ``Frame Time: .0083333``, channel names in any letter
case (``ZPosition``), 0-frame files, ``{`` on the joint's own line, joint names with spaces or
colons, and exactly one extra frame line beyond the declared count (written by some exporters; it
is dropped, with the declared count kept). Everything else that is not a well-formed BVH raises
``BvhError`` naming the file, the line (where there is one) and the problem: empty or
whitespace-only files, binary or non-UTF-8 data, a truncated hierarchy or motion block, frame
lines with fewer or more values than the channels declare, fewer frames than declared or more than
one extra, NaN / infinite / non-numeric values, unknown channel names, duplicate joint names,
``Frame Time`` not a positive number, more than one ``ROOT``, and files that cannot be read.

Position channels replace the joint's OFFSET (as bvhio reads them); a joint without them is
translated by its OFFSET. Rotation channels are applied in the order the ``CHANNELS`` line lists
them (intrinsic, ``R = R_first @ R_second @ R_third``).

The writer puts each joint's Euler angles in its own channel order, continuous from frame to frame
(``rotations.continuous_euler``: no 360-degree or branch jumps) and exact next to gimbal lock, and
formats every value as ``'%.6f'`` does (``format_fixed6``, a vectorised formatter producing the
same text, ``-0.000000`` included). It reuses the source header only while the motion's skeleton
is the one that header describes, otherwise it writes a fresh hierarchy; a changed frame time is
written in full (``repr``). ``write_bvh`` is atomic: the file appears whole or not at all.

Speed and memory: numpy's C reader parses the frame lines straight from the bytes (for files over
1 MB straight from the file), a few thousand rows at a time, each piece converted at once, so a
long take's text or values are never held whole; the writer converts and formats in pieces too.
The parsed hierarchy is cached by its exact text (datasets share one skeleton), and Euler angles
are converted for all joints of one rotation order at once. A ``Frames:`` count larger than the
file's bytes can hold allocates nothing.

bvhio (https://github.com/Wasserwecken/bvhio) is used only in the tests, as an independent oracle.
"""
from .channels import channels_to_pose, pose_to_channels
from .reader import _HEAD_BYTES, BvhError, BvhSource, parse_bvh, read_bvh  # noqa: F401 (_HEAD_BYTES: tests)
from .writer import _format_rows, atomic_write_text, format_bvh, format_fixed6, write_bvh  # noqa: F401

__all__ = ["BvhError", "BvhSource", "atomic_write_text", "channels_to_pose", "format_bvh", "format_fixed6",
           "parse_bvh", "pose_to_channels", "read_bvh", "write_bvh"]

"""What a file from another skeleton cannot give the model: the checkpoint's joints that have no role.

A file mapped onto the checkpoint's skeleton (``rig.Rig.onto``) has nothing for the checkpoint's
joints without a role (Xia's fingers), so they come in at the training mean. But the model reads
them: Xia's finger bases move by a third of a degree with the hand, the normaliser scales that to
unit variance, and a clip whose fingers stand still looks to the network like another kind of clip
(the style clip's estimated style flipped for 2 of 14 clips checked; single judges lost up to 6.5
points of style on re-expressed test clips).

That motion is not free: on the Xia training frames it is a near-linear function of the body's own
channels (validation R^2 0.68-0.97 per channel). So ``RoleFill`` predicts those channels from the
rest of the pose, frame by frame, with a ridge regression fitted on the training frames when the
checkpoint is made (``fit_fill``), and ``pipeline.prepare`` puts the prediction in, for the model
only, on every file: a file on the checkpoint's own skeleton too, so that a clip reads the same
whatever skeleton it comes on (a Xia clip and its re-expression on another rig give the model the
same input to float32 rounding), and no imperceptible finger motion steers its style. The file's
own finger rotations are kept (the model's change is applied to them).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

ALPHA = 1.0  # ridge penalty on normalised channels; tens of thousands of frames make it nearly least squares


@dataclass
class RoleFill:
    """Normalised feature channels ``outputs`` predicted as ``weight @ x[inputs] + bias`` per frame."""

    inputs: np.ndarray  # (I,) channel indices read
    outputs: np.ndarray  # (O,) channel indices written
    weight: np.ndarray  # (O, I)
    bias: np.ndarray  # (O,)

    def apply(self, xn: np.ndarray) -> np.ndarray:
        """Normalised features ``xn (C, T)`` with the ``outputs`` channels predicted from the ``inputs``."""
        out = np.array(xn, dtype=float, copy=True)
        out[self.outputs] = self.weight @ out[self.inputs] + self.bias[:, None]
        return out

    def to_payload(self) -> dict:
        return {"inputs": torch.as_tensor(self.inputs, dtype=torch.int64),
                "outputs": torch.as_tensor(self.outputs, dtype=torch.int64),
                "weight": torch.as_tensor(self.weight, dtype=torch.float64),
                "bias": torch.as_tensor(self.bias, dtype=torch.float64)}

    @classmethod
    def from_payload(cls, p: dict) -> "RoleFill":
        fill = cls(p["inputs"].numpy().astype(np.int64), p["outputs"].numpy().astype(np.int64),
                   p["weight"].double().numpy(), p["bias"].double().numpy())
        if fill.weight.shape != (len(fill.outputs), len(fill.inputs)) or fill.bias.shape != (len(fill.outputs),):
            raise ValueError("fill shapes do not agree")
        return fill


def fit_fill(xn: np.ndarray, joints: np.ndarray, constant: np.ndarray, alpha: float = ALPHA) -> RoleFill | None:
    """The fill of ``joints``' channels (4 per joint) from every other channel, fitted on the
    normalised training clips ``xn (N, C, T)`` frame by frame; ``constant (C,)``: channels that never
    move in training (not read, not predicted). None when there is nothing to predict."""
    c = xn.shape[1]
    roleless = np.zeros(c, dtype=bool)
    roleless[(4 * np.asarray(joints, dtype=np.int64)[:, None] + np.arange(4)).ravel()] = True  # as hold_roleless
    outputs = np.flatnonzero(roleless & ~constant)
    inputs = np.flatnonzero(~roleless & ~constant)
    if len(outputs) == 0 or len(inputs) == 0 or xn.shape[0] == 0:
        return None
    frames = np.ascontiguousarray(xn.transpose(0, 2, 1)).reshape(-1, c)
    x, y = frames[:, inputs], frames[:, outputs]
    mx, my = x.mean(axis=0), y.mean(axis=0)
    xc, yc = x - mx, y - my
    weight = np.linalg.solve(xc.T @ xc + alpha * np.eye(len(inputs)), xc.T @ yc).T  # (O, I)
    return RoleFill(inputs, outputs, weight, my - weight @ mx)

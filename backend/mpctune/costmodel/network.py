"""The paper's regressor as a vectorised ensemble: M copies of an l → 24 → 8 → 1 MLP.

The members' weights are stacked along a leading axis, so one batched matrix product
evaluates all of them on the same inputs; training the ensemble costs about as much as
training one network of M times the width.  Hidden units use tanh, so the learned cost is
smooth in the features (the tuner estimates gradients by finite differences).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch
from numpy.typing import NDArray

from mpctune.errors import InvalidInputError

HIDDEN = (24, 8)
"""Hidden layer widths of the paper's network."""

_LAYERS = ("1", "2", "3")


@dataclass(frozen=True)
class Standardiser:
    """Affine scaling of features (and grades) fitted on the training split.

    Parameters
    ----------
    mean, scale : ndarray, shape (l,)
        Subtracted and divided column-wise; ``scale`` is 1 where a column is constant.
    """

    mean: NDArray[np.float64]
    scale: NDArray[np.float64]

    @classmethod
    def fit(cls, X: NDArray[np.float64], weights: NDArray[np.float64]) -> Standardiser:
        """Weighted column mean and standard deviation of ``X`` (n, l) with weights (n,)."""
        w = weights / weights.sum()
        mean = w @ X
        std = np.sqrt(w @ (X - mean) ** 2)
        scale = np.where(std > 1e-12 * np.maximum(1.0, np.abs(mean)), std, 1.0)
        return cls(mean=np.asarray(mean, dtype=np.float64), scale=scale.astype(np.float64))

    def apply(self, X: NDArray[np.float64]) -> NDArray[np.float64]:
        """``(X − mean) / scale``, same shape as ``X``."""
        return np.asarray((X - self.mean) / self.scale, dtype=np.float64)


class EnsembleMLP(torch.nn.Module):
    """M independent MLPs l → 24 → 8 → 1 evaluated in one batched pass.

    Parameters
    ----------
    n_features : int
        Input width ``l``.
    n_members : int
        Ensemble size ``M``.
    generator : torch.Generator, optional
        Source of the initial weights (Glorot-uniform, zero biases); None leaves them zero
        (for loading a state dict).
    dtype : torch.dtype
        Parameter dtype.
    """

    W1: torch.nn.Parameter
    b1: torch.nn.Parameter
    W2: torch.nn.Parameter
    b2: torch.nn.Parameter
    W3: torch.nn.Parameter
    b3: torch.nn.Parameter

    def __init__(
        self,
        n_features: int,
        n_members: int,
        *,
        generator: torch.Generator | None = None,
        dtype: torch.dtype = torch.float32,
    ) -> None:
        super().__init__()
        if n_features < 1 or n_members < 1:
            raise InvalidInputError("an ensemble needs at least one feature and one member")
        widths = (n_features, *HIDDEN, 1)
        self.n_features = n_features
        self.n_members = n_members
        for name, fan_in, fan_out in zip(_LAYERS, widths[:-1], widths[1:], strict=True):
            weight = torch.zeros(n_members, fan_in, fan_out, dtype=dtype)
            if generator is not None:
                bound = float(np.sqrt(6.0 / (fan_in + fan_out)))
                weight.uniform_(-bound, bound, generator=generator)
            bias = torch.zeros(n_members, 1, fan_out, dtype=dtype)
            self.register_parameter(f"W{name}", torch.nn.Parameter(weight))
            self.register_parameter(f"b{name}", torch.nn.Parameter(bias))

    def forward(self, X: torch.Tensor) -> torch.Tensor:
        """Outputs of every member, shape (M, n), for inputs of shape (n, l) or (M, n, l)."""
        h = torch.tanh(torch.matmul(X, self.W1) + self.b1)
        h = torch.tanh(torch.baddbmm(self.b2, h, self.W2))
        return torch.baddbmm(self.b3, h, self.W3).squeeze(-1)

    def squared_weights(self) -> torch.Tensor:
        """Sum of squared weights (not biases) per member, shape (M,), for weight decay."""
        total = torch.zeros(self.n_members, dtype=self.W1.dtype)
        for name in _LAYERS:
            total = total + getattr(self, f"W{name}").pow(2).sum(dim=(1, 2))
        return total

    def plain_state(self) -> dict[str, torch.Tensor]:
        """The parameters as detached, contiguous tensors (for saving)."""
        return {k: v.detach().clone().contiguous() for k, v in self.state_dict().items()}

    def select_members(self, other: EnsembleMLP, take: torch.Tensor) -> None:
        """Copy the parameters of members where ``take`` (M,) is true from ``other``."""
        with torch.no_grad():
            for (_, mine), (_, theirs) in zip(
                self.named_parameters(), other.named_parameters(), strict=True
            ):
                mine[take] = theirs[take]

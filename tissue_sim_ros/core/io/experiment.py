"""The measurement record every reader produces and every fit consumes: one experiment."""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np


@dataclass(frozen=True)
class Experiment:
    """One indentation experiment, starting from rest.

    Attributes
    ----------
    specimen, name : str
    index_in_specimen : int
        0 for the first loading of the specimen, 1 for the second, ...
    time_s, depth_m, force_N : ndarray, shape (n,)
    source : str
        File (and line) it came from, for messages.
    area_m2, height_m : float or None
        Specimen geometry where known (loaded area, m^2; height, m): what a finite-strain
        law needs to turn stress into force.
    """

    specimen: str
    name: str
    index_in_specimen: int
    time_s: np.ndarray
    depth_m: np.ndarray
    force_N: np.ndarray
    source: str = ''
    area_m2: float | None = None
    height_m: float | None = None

    @property
    def label(self) -> str:
        return f'{self.specimen}/{self.name}' if self.specimen else self.name

    def with_force(self, force_N: np.ndarray, source: str | None = None) -> Experiment:
        """Return the same experiment with another force record (N), e.g. synthetic."""
        return replace(self, force_N=force_N, source=self.source if source is None else source)

"""FRF points read back for identification: from an ``ema run``'s ``ema.h5``
(:func:`hydromodal.ema.store.load_frf`) or another system's UFF 58 records
(:func:`hydromodal.ema.uff.read_uff_frf`)."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from hydromodal.keyed import KeyedFields


@dataclass(frozen=True)
class FrfData(KeyedFields):
    """SIMO accelerance points at one exciter, SI: ``h`` in (m/s^2)/N.

    ``data["h"]`` (every field name as a key) still works: the readers returned a dict of
    these keys before (model-notes §38.3).
    """

    frequency_hz: np.ndarray  #: (F,) strictly increasing
    h: np.ndarray  #: (S, F) complex accelerance
    noise: np.ndarray | None  #: (S, F) 1-sigma of ``h`` (None: not known, UFF)
    sensor_names: list[str]
    range_hz: tuple[float, float]  #: the band the test was run over
    structure: str = ""  #: the structure file's text (our own runs)
    structure_name: str = ""
    stages: list = field(default_factory=list)  #: the run's stages (our own runs)
    notes: list[str] = field(default_factory=list)  #: what the reader noticed
    units: list[str] = field(default_factory=list)  #: UFF: the records' units
    reference: str = ""  #: UFF: the reference point and direction
    kinds: list[str] = field(default_factory=list)  #: UFF: the FRF kinds read

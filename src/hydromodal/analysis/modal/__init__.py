"""SIMO modal identification on any frequency grid (pure numpy/scipy).

``identify`` finds the modes of accelerance FRFs, fits them jointly with residual terms,
checks that the fit explains the data to the noise and reports where it does not.
"""

from hydromodal.analysis.modal.identify import FitMode, ModalFit, identify
from hydromodal.analysis.modal.residual import Unexplained
from hydromodal.analysis.modal.shapes import mac, mac_matrix, mpc, mpd, real_shape
from hydromodal.analysis.modal.stabilisation import StabilityCriteria

__all__ = ["FitMode", "ModalFit", "StabilityCriteria", "Unexplained", "identify", "mac",
           "mac_matrix", "mpc", "mpd", "real_shape"]

"""hydromodal — servo-hydraulic exciter control, simulation and analysis for EMA.

SI units inside; the command line and the UI speak mm, Hz, mm/s and %.
"""

from hydromodal.config import RigConfig, load_config

__all__ = ["RigConfig", "load_config", "__version__"]
__version__ = "0.1.0"

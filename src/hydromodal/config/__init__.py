"""Rig configuration: validated sections (``rig.py``) and the one table of limits
(``limits.py``).  SI units inside; TOML in and out."""

from hydromodal.config.rig import RigConfig, config_from_dict, decode_text, load_config

__all__ = ["RigConfig", "config_from_dict", "decode_text", "load_config"]

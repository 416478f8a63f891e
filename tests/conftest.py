"""Shared pytest configuration: quiet Drake deprecation chatter, headless matplotlib."""

import os
import warnings

os.environ.setdefault("MPLBACKEND", "Agg")
warnings.filterwarnings("ignore", category=DeprecationWarning, module="pydrake")

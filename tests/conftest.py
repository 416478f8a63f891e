"""Shared pytest configuration: quiet Drake deprecation chatter, headless matplotlib, and a
fresh GP model cache per test session (a model cached by an earlier run of other code must
not decide a test's outcome)."""

import os
import tempfile
import warnings

os.environ.setdefault("MPLBACKEND", "Agg")
os.environ["EIC_DRAKE_CACHE"] = tempfile.mkdtemp(prefix="eic_drake_test_cache_")
warnings.filterwarnings("ignore", category=DeprecationWarning, module="pydrake")

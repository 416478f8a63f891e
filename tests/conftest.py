"""Shared pytest configuration: quiet Drake deprecation chatter, headless matplotlib, a
fresh GP model cache per test session (a model cached by an earlier run of other code must
not decide a test's outcome), and one BLAS thread (the GP tests' 500-point products are
4x slower with OpenBLAS threads on a busy 2-core machine; set before numpy is imported)."""

import os
import tempfile
import warnings

from eic_drake.blas import pin_one_thread  # imports no numpy

os.environ.setdefault("MPLBACKEND", "Agg")
pin_one_thread()
os.environ["EIC_DRAKE_CACHE"] = tempfile.mkdtemp(prefix="eic_drake_test_cache_")
warnings.filterwarnings("ignore", category=DeprecationWarning, module="pydrake")

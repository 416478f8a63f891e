"""The CEIC law of a variant by name (published or flat), see docs/controllers.md."""

from __future__ import annotations

from eic_drake.errors import ConfigurationError
from .core import VARIANTS
from .flat import FlatCascade
from .published import PublishedCascade


def CascadeLaw(model, order=None, variant: str = "published", **options):  # noqa: N802 (the law's historic name)
    """The CEIC law of a variant: :class:`PublishedCascade` or :class:`FlatCascade`.

    Parameters
    ----------
    model : DynamicsModel
        Controller model with ``n < m``.
    order : sequence of str, optional
        Elimination order (:func:`resolve_order`).
    variant : {"published", "flat"}
        Paper 001 as written, or our flat cascade.
    **options
        Passed to the class (``bem_reference``, ``bem_acceleration``, ``bem_velocity``,
        ``period``, ``singular_tolerance``, ``bem_step_tolerance``).
    """
    if variant not in VARIANTS:
        raise ConfigurationError(f"CEIC variant must be one of {', '.join(VARIANTS)}, got '{variant}'")
    cls = FlatCascade if variant == "flat" else PublishedCascade
    return cls(model, order, **options)

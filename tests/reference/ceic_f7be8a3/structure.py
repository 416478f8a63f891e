"""The cascade's structure functions at f7be8a3: unchanged since, so the live module itself (the
lean pass changed core, flat, system and the package's __init__ only; those stay frozen copies)."""

from eic_drake.controllers.ceic.structure import (CascadeGains, Level, back_substitute, cascade_sizes,  # noqa: F401
                                                  eliminate, rank_report, resolve_order)

"""Sub-commands of the ``eic-drake`` command line (one module per topic)."""

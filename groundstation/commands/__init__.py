"""Sub-commands of the ``groundstation`` CLI, one module each (see ``groundstation.cli``)."""

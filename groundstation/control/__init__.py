"""The NMPC of the paper (opengen problem, embedded PANOC solver). Pure computation, no I/O."""

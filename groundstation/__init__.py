"""aerial-print ground station: plan, slice, fly and record chunk-based aerial 3D prints."""

__version__ = "0.1.0"

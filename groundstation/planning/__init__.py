"""Mesh decomposition: BSP tree of planar cuts chosen by beam search, and the print order."""

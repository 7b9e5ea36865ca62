"""Episode data: schema, HDF5 files and manifest, haptic tensors, torch datasets, generation.

See docs/dataset.md.
"""

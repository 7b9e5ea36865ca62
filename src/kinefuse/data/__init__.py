"""Episode data: HDF5 files and manifest (names in `kinefuse.schema`), haptic tensors, torch datasets,
generation, augmentation.

See docs/dataset.md.
"""

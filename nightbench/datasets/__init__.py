"""Datasets on disk: nightbench's own layout and RNW's layouts, read through one interface.

``open_dataset(path)`` detects the layout; builders write with :class:`~nightbench.datasets.writer.DatasetWriter`.
The layouts are documented in docs/dataset_layout.md.
"""

from nightbench.datasets.dataset import Dataset, Frame, open_dataset

__all__ = ["Dataset", "Frame", "open_dataset"]

"""The shared synthetic nuScenes dataroot (tests/support/nuscenes.py) holds its tables and files."""

from __future__ import annotations

import pytest
from support.nuscenes import VERSION, synthetic_dataroot, synthetic_nusc


@pytest.mark.slow  # generates the shared synthetic dataroot (about 30 s of CPU) when it runs first
def test_synthetic_dataroot_has_the_tables_and_files():
    root = synthetic_dataroot()
    assert (root / VERSION / "sample_data.json").is_file()
    nusc = synthetic_nusc()
    for rec in nusc.sample_data[:50]:
        assert (root / rec["filename"]).is_file()

"""Visual reports: the self-contained HTML report of a result and the GT viewers.

- :mod:`.colorize`: the fixed colour maps and ranges per dataset kind;
- :mod:`.overlay`: sparse GT / error points over an image;
- :mod:`.cloud`: GT back-projected to a camera-frame point cloud, PLY export via open3d;
- :mod:`.plots`: matplotlib plots (error by depth, by darkness, AbsRel distribution);
- :mod:`.frames`: the per-frame panels (best / median / worst);
- :mod:`.html`: the page (``build_report``); :mod:`.show`: ``show_gt``.
"""

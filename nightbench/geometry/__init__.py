"""Rigid transforms, pose interpolation and projection: pure numpy, vectorized, float64.

Every transform is named ``T_<to>_<from>``: it maps points from frame ``<from>`` into ``<to>``.
"""

"""nightbench: reproducible nighttime monocular depth benchmarks.

Data flows one way: raw logs -> readers -> geometry -> builders -> dataset on disk
-> predictors -> metrics -> reports. See docs/architecture.md.
"""

__version__ = "0.1.0"

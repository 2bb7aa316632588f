"""Split and protocol definitions shipped as data (``protocols/*.yaml``), installed as ``nightbench.splits``."""

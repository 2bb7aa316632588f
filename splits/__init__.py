"""Split and protocol definitions shipped as data (``splits/protocols/*.yaml``); installed beside ``nightbench``."""

"""nightbench's command line: thin click wrappers over library functions."""

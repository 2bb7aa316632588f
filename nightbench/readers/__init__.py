"""Readers for raw sensor logs: parse files into numpy arrays, with one-line errors naming the bad file."""

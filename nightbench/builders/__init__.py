"""Builders that turn raw logs into benchmark datasets."""

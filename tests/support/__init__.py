"""Helpers and session fixtures shared by the test modules (synthetic worlds, built once per test run)."""

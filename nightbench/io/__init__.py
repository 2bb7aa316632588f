"""Atomic file writes and content hashing shared by every stage that writes to disk."""

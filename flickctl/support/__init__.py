"""Shared support every layer may use: the trial store, output paths, provenance records, the YAML reader."""

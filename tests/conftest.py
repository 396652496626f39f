"""Shared test setup. pytest puts this folder on sys.path, so the subfolders' tests import the
independent references (`reference`, `regimes`) by name."""

"""Test support shared by the test modules: paths, the data copies, scratch projects."""

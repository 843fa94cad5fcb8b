"""Test-suite root: its folder is on sys.path (pytest's rootless conftest), so every test
module can import the shared helpers next to it (``process_table``)."""

"""The reference KED finite-element model of the flexible four-bar with piezo control."""

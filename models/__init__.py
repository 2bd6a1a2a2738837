"""The default character bundles (``bundles/*``), shipped as package data (``motions_runtime.paths``)."""

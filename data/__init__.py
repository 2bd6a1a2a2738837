"""The bundled sample characters and motion clips (see LICENSES.md), shipped as package data (``motions_runtime.paths``)."""

"""The frozen prompt encoders (text, image, ConSE class embeddings), shipped as package data (``motions_runtime.paths``)."""

"""The pipeline's stages: each reads channels, calls the library and writes channels."""

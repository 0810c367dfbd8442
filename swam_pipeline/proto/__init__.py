"""Generated protobuf modules of the project's own schemas (schemas/swam/*.proto)."""

"""Package data mapped from the checkout's top-level configs/, migrations/ and worlds/ (see pyproject.toml)."""

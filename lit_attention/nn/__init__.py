"""Plain torch building blocks (no Lightning): the shared CNN + MLP and crop encodings."""

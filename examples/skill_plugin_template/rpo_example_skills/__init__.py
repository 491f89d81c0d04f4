"""An example rpo plugin package (see docs/writing-plugins.md in the rpo repository)."""

"""Self-supervised training data: real skill executions in physics, labelled from what happened."""

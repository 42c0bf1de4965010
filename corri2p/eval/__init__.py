"""Evaluation: the method-independent predictions file (pass one writes it), scoring it against
the frozen test pairs (pass two), and the leaderboards."""

"""Robustness: derived test sets (corruptions of a prepared test set, frozen like it) and their
leaderboard (docs/ROBUSTNESS.md)."""

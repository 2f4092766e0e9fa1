"""pneu-web."""

"""Peer implementations run beside ours for speed figures (critiq-bench-peers runs them as scripts)."""

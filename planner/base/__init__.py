"""Foundations every room uses: user errors, argument checks, progress bars, checked file writes."""

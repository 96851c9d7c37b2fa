"""Renderers: pure functions from a CertificationResult to text (console, JSON, JUnit, HTML)."""

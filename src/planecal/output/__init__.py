"""Outputs: RESULT.json, summaries, figures and the HTML reports."""

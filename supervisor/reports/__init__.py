"""After a run: summary.json, run figures and page, design figures."""

"""Reports of the actions: Markdown tables and PNG figures."""

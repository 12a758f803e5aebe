"""Report templates, installed as ``modbench.reporting.templates`` (see pyproject.toml)."""

"""Report templates, installed as ``modbench.templates`` (see pyproject.toml)."""

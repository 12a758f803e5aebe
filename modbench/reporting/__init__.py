"""The report: HTML and PDF from one template (``build``), plots and filmstrips. The template lives
in the repository's ``reports/templates`` (installed as ``modbench.reporting.templates``)."""

"""The HTML certification report: context, figures and templates."""

__all__: list[str] = []  # context (render_html), figures and templates are imported by name

"""The HTML certification report: context, figures and templates."""

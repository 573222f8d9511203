"""The application: scene schema, parsing and checks, the mpsfem command line, plots, export,
studies, analysis and the validation cases (docs/architecture.md).
"""

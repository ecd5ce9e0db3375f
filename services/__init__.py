"""manami's processes: one package per service, plus the command line (``services.cli``)."""

"""Offline jobs behind the ``tgn`` command (one module per subcommand)."""

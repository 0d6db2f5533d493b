"""commands: the CLI's handlers, on the top floor with ``cli``, so that they may use every room below."""

"""The one exception type for errors a user can cause (bad names, files, fields, values)."""


class UserError(Exception):
    """Printed by app.py as one line `error: ...`, exit code 2. Name the file and field."""

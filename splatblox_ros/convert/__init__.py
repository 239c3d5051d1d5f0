"""Message <-> numpy conversions: the only code that reads or writes message fields.

Every malformed message raises :class:`ConversionError`, whose text names the field and the problem.
"""


class ConversionError(ValueError):
    """A message that cannot be converted: wrong sizes, missing fields, unknown encodings."""

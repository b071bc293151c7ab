"""Errors of the message layer."""


class MessageError(Exception):
    """A message could not be built, serialised or deserialised."""


class UnknownTypeError(MessageError):
    """A message type name is malformed or not in the typestore."""

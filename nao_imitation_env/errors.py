"""Exceptions a user can cause (bad file, bad datagram, bad address...).

Every error that a user's input can trigger derives from :class:`NaoImitationError`, so the
command line turns it into one readable line and a non-zero exit instead of a traceback.
"""


class NaoImitationError(Exception):
    """Base class of all errors caused by input to nao-imitation (files, datagrams, addresses)."""

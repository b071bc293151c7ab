"""Errors of the ROS 1 transport."""

from __future__ import annotations


class Ros1Error(Exception):
    """Something went wrong talking ROS 1."""


class MasterError(Ros1Error):
    """The ROS master answered a call with a failure code (e.g. getParam of an unknown key)."""


class MasterUnreachableError(Ros1Error):
    """The ROS master could not be reached at ROS_MASTER_URI (refused, timed out, bad address)."""


class HeaderError(Ros1Error):
    """A TCPROS connection header was malformed, truncated or reported an error."""


class GraphNameError(Ros1Error):
    """A ROS graph name or a command-line remapping was malformed."""


class LocalAddressError(Ros1Error):
    """Our servers cannot listen on the advertised host (ROS_IP / ROS_HOSTNAME not an address of this machine)."""

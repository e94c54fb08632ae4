"""Shared library of the adaptive payload estimation study (imported as ``lib``)."""

"""nanoflie subpackage."""

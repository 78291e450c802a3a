"""Data: the prepared-snippet format and Dataset (snippets), rendered stand-in worlds (synthetic), the source
registry (sources) and class lists (classes)."""

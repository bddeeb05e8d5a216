# safety=none: no guard at all; only a boundary violation ends an episode (no heading-filter stops).
name: none

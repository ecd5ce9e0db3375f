"""Tools that make the bus usable: echo, inject, record, replay."""

"""``manami up``: the whole robot as separate processes, and the process handling tests reuse."""

"""The simulated participant: a person model that responds to actions and gets bored (``person``),
its parameters (``settings``) and its service on the bus (``__main__``)."""

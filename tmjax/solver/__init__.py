"""The solver core: settings, loop state, step-size control, events, maxima, ensembles."""

"""The paper's experiment, headless: protocol, scheduling on all cores, results, figures, claims."""

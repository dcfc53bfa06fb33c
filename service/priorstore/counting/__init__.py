"""How contributions become counts (the counting rules), what counts mean as a prior (the
Dirichlet), and the one place a contribution is applied or retracted."""

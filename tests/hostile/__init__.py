"""Issue 13: mrtool as a careless or hostile user meets it. One module per area; every test here
failed on the code before issue 13."""

"""Headless runs and many of them: one run and its summary (`experiment`, `runspec`), the four controllers
in one run and the paper's figures (`compare`, `figures`), `bench`, and `sweep`. Stands on `app.world`;
never imports `app.web`."""

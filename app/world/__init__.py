"""The simulated arm and one tick: MuJoCo's plant (`sim`, `plant`, `drag`), the passivity ledger, the
scenarios, and `Session`, which runs one control period of a controller on them. Imports nothing of app/
outside this package: the web page and the studies both stand on it."""

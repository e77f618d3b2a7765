"""The web app: the viser page (`ui`, `interaction_ui`, `compare_ui`, `robot_view`), its real-time control
thread (`live_loop`), the hand-over to the telemetry thread (`handover`, `live_telemetry`) and the server
that starts them all (`server`). Stands on `app.world`; never imports `app.studies`."""

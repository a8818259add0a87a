"""What a finished run is shown as: videos (`render`) and figures (`plots`).
Imports `sim` and below."""

"""web: the browser body. An ASGI app (Starlette on uvicorn, WebSockets) serving the avatar page
(``/``: camera, microphone, arms and voice in a browser) and the experimenter's console
(``/console?token=...``), bridged to the bus."""

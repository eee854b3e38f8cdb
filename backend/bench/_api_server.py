"""The server the API benchmark loads: the real app plus one trivial POST, on one port.

Run as ``python -m backend.bench._api_server DATA_DIR PORT [SEED_SOURCE [IDENTIFY_CACHE_SIZE]]``.
"""

from __future__ import annotations

import sys
from pathlib import Path

import uvicorn

from backend.api.main import create_app
from backend.settings import Settings


def main() -> None:
    """Serve the app (with ``POST /bench/trivial``) on 127.0.0.1:PORT."""
    data_dir, port = Path(sys.argv[1]), int(sys.argv[2])
    settings = Settings(
        data_dir=data_dir,
        seed_source=sys.argv[3] if len(sys.argv) > 3 else "auto",
        submit_rate_per_minute=10**9,
        submit_rate_per_address_per_minute=10**9,  # every bench client is 127.0.0.1
        gold_share=0.0,
        identify_cache_size=int(sys.argv[4]) if len(sys.argv) > 4 else 4096,
    )
    app = create_app(settings, on_ready=lambda: print("ready", flush=True))

    @app.post("/bench/trivial")
    async def trivial(body: dict[str, object]) -> dict[str, bool]:
        return {"ok": True}

    # As `deixis serve` runs it (uvicorn picks uvloop and httptools when installed), named here
    # so the benchmark fails rather than silently measuring the pure-Python loop or parser;
    # no access log, which would be a line per request.
    uvicorn.run(
        app,
        host="127.0.0.1",
        port=port,
        loop="uvloop",
        http="httptools",
        log_level="warning",
        access_log=False,
    )


if __name__ == "__main__":
    main()

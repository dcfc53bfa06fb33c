"""The HTTP floor: the least a FastAPI endpoint can do, served the way `priorstore serve` serves.

``/echo?size=N`` reads a POST's body and answers N bytes: what moving a request and its answer
through uvicorn costs, for the query figure's sizes (`query_ab.py`).

Run: ``python bench/trivial_app.py PORT``.
"""

import sys

import uvicorn
from fastapi import FastAPI, Request, Response

app = FastAPI()


@app.get("/healthz")
async def healthz() -> Response:
    return Response(b'{"status":"ok"}', media_type="application/json")


@app.post("/echo")
async def echo(request: Request, size: int) -> Response:
    await request.body()
    return Response(bytes(size), media_type="application/x-npz")


if __name__ == "__main__":
    uvicorn.run(app, host="127.0.0.1", port=int(sys.argv[1]), log_level="warning", access_log=False)

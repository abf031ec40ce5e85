"""`ram-drake memory serve MEM`: a local page to browse an affordance memory and annotate photos.

The page (static/annotate.html, .js, .css) lists the store's records with their images and
waypoints. A user drops in a photo, clicks the contact and the end of the motion, optionally paints
a mask or picks a mask file, names the task and the object, and saves. Saving runs exactly what
`ram-drake memory add-custom` runs: `extract_custom_record` (sources/custom.py) validates the
annotation and `MemoryStore.append` appends it atomically; what either rejects comes back as the
page's error message, and nothing is written.

The server is the standard library's ThreadingHTTPServer. It binds 127.0.0.1 unless told otherwise
and refuses any non-loopback address without allow_remote: whoever reaches the page can write to
the memory. JSON API (pixels are (u, v), u right, v down):

    GET  /api/records                 {"store", "records": [{id, task, object_name, source, waypoints,
                                       image_size, image_url, mask_url, missing, provenance}, ...]}
    GET  /api/records/<id>/image      the record's PNG (mask: .../mask)
    POST /api/uploads?kind=image|mask the bytes of an image file (Content-Type application/octet-stream,
                                       X-File-Name: its name, %-encoded) -> {id, kind, name, width,
                                       height, url}:
                                       decoded as add-custom decodes files; the page shows the decoded
                                       pixels (url, a PNG), so a click lands on the pixel that is stored
    POST /api/records                 {"image": upload id, "mask": upload id or null, "task", "object_name",
                                       "start": [u, v], "end": [u, v], "waypoints": K (optional)}
                                       -> 201 {"record": ...} or 400 {"error": "..."}

Writes need a JSON or octet-stream body, which a page of another site cannot send without a CORS
preflight (never granted), and requests to a loopback server must name a loopback Host (no DNS
rebinding).
"""

from __future__ import annotations

import io
import ipaddress
import json
import logging
import re
import socket
import threading
import uuid
from collections import OrderedDict
from dataclasses import dataclass
from http import HTTPStatus
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from importlib import resources
from pathlib import Path
from typing import Any
from urllib.parse import parse_qs, unquote, urlsplit

import numpy as np

from ram_drake.memory.record import RecordError
from ram_drake.memory.sources.custom import (
    DEFAULT_WAYPOINTS,
    extract_custom_record,
    mask_image_from_bytes,
    rgb_image_from_bytes,
)
from ram_drake.memory.store import MemoryStore, MemoryStoreError, UnknownRecordError

logger = logging.getLogger(__name__)

DEFAULT_HOST = "127.0.0.1"
DEFAULT_PORT = 8770
MAX_UPLOAD_BYTES = 64 * 1024 * 1024  # one photo or mask file
MAX_JSON_BYTES = 64 * 1024
KEPT_UPLOADS = 32  # decoded uploads held in memory for saving (oldest dropped first)
STATIC_FILES = {
    "/": ("annotate.html", "text/html; charset=utf-8"),
    "/annotate.js": ("annotate.js", "text/javascript; charset=utf-8"),
    "/annotate.css": ("annotate.css", "text/css; charset=utf-8"),
}
_RECORD_FILE = re.compile(r"^/api/records/([A-Za-z0-9][A-Za-z0-9._-]*)/(image|mask)$")
_UPLOAD_FILE = re.compile(r"^/api/uploads/([0-9a-f]{32})\.png$")


class ServeError(ValueError):
    """The server cannot start as asked (a non-loopback host without allow_remote, a bad port)."""


class AnnotationError(ValueError):
    """A request the page sent is malformed or its annotation is invalid; the message is shown there."""


def is_loopback_host(host: str) -> bool:
    """Whether `host` is "localhost" or a loopback IP address (127.0.0.0/8, ::1). Other names are not
    resolved (no DNS lookup): they count as non-loopback."""
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host.strip("[]")).is_loopback
    except ValueError:
        return False


@dataclass(frozen=True)
class Upload:
    """A decoded upload: an RGB image (H, W, 3) uint8 or a mask (H, W) bool."""

    kind: str  # "image" or "mask"
    name: str
    pixels: np.ndarray

    def png(self) -> bytes:
        from PIL import Image

        pixels = self.pixels.astype(np.uint8) * 255 if self.kind == "mask" else self.pixels
        buffer = io.BytesIO()
        Image.fromarray(pixels).save(buffer, format="PNG")
        return buffer.getvalue()


class AnnotationService:
    """What the page's API does, without HTTP: list records, decode uploads, save annotations."""

    def __init__(self, store_path: str | Path):
        self.store_path = Path(store_path)
        MemoryStore.open(self.store_path, create=True)  # a bad directory fails now, not on the first save
        self._uploads: OrderedDict[str, Upload] = OrderedDict()
        self._lock = threading.Lock()

    def store(self) -> MemoryStore:
        """The store as it is on disk now (other processes may have appended)."""
        return MemoryStore.open(self.store_path, check_files=False)

    def records(self) -> dict[str, Any]:
        store = self.store()
        return {"store": str(store.root), "records": [_record_json(store, r) for r in store.records()]}

    def record_file(self, record_id: str, which: str) -> bytes:
        store = self.store()
        record = store.get(record_id)
        path = store.root / (record.image_path if which == "image" else record.mask_path)
        try:
            return path.read_bytes()
        except FileNotFoundError:
            raise UnknownRecordError(f"record {record_id}: {path.name} is missing") from None

    def upload(self, kind: str, data: bytes, name: str) -> dict[str, Any]:
        """Decode an uploaded image or mask file the way add-custom decodes files."""
        if kind == "image":
            pixels = rgb_image_from_bytes(data, name)
        elif kind == "mask":
            pixels = mask_image_from_bytes(data, f"mask {name}")
        else:
            raise AnnotationError(f"upload kind must be 'image' or 'mask', got {kind!r}")
        upload_id = uuid.uuid4().hex
        with self._lock:
            self._uploads[upload_id] = Upload(kind, name, pixels)
            while len(self._uploads) > KEPT_UPLOADS:
                self._uploads.popitem(last=False)
        height, width = pixels.shape[:2]
        return {
            "id": upload_id,
            "kind": kind,
            "name": name,
            "width": width,
            "height": height,
            "url": f"/api/uploads/{upload_id}.png",
        }

    def upload_png(self, upload_id: str) -> bytes:
        return self._upload(upload_id, None).png()

    def save(self, request: Any) -> dict[str, Any]:
        """Validate an annotation and append it (the same functions as `memory add-custom`)."""
        if not isinstance(request, dict):
            raise AnnotationError("the annotation must be a JSON object")
        image = self._upload(request.get("image"), "image")
        mask_id = request.get("mask")
        mask = None if mask_id is None else self._upload(mask_id, "mask").pixels
        waypoint_count = request.get("waypoints", DEFAULT_WAYPOINTS)
        if not isinstance(waypoint_count, int) or isinstance(waypoint_count, bool):
            raise AnnotationError(f"waypoints must be an integer, got {waypoint_count!r}")
        extracted = extract_custom_record(
            image.pixels,
            _text(request, "task"),
            _text(request, "object_name"),
            _pixel(request, "start"),
            _pixel(request, "end"),
            mask=mask,
            waypoint_count=waypoint_count,
            image_name=image.name,
        )
        extracted.provenance["tool"] = "ram-drake memory serve"
        store = MemoryStore.open(self.store_path, create=True)
        record = extracted.append_to(store)
        return {"record": _record_json(store, record)}

    def _upload(self, upload_id: Any, kind: str | None) -> Upload:
        with self._lock:
            upload = self._uploads.get(upload_id) if isinstance(upload_id, str) else None
        if upload is None:
            what = f"{kind} " if kind else ""
            raise AnnotationError(f"no uploaded {what}file {upload_id!r} (drop the file in again)")
        if kind is not None and upload.kind != kind:
            raise AnnotationError(f"upload {upload_id} is a {upload.kind}, not a {kind}")
        return upload


def _record_json(store: MemoryStore, record) -> dict[str, Any]:
    missing = not (store.root / record.image_path).is_file() or not (store.root / record.mask_path).is_file()
    return {
        "id": record.record_id,
        "task": record.task,
        "object_name": record.object_name,
        "source": record.source,
        "waypoints": record.waypoints.tolist(),
        "image_size": list(record.image_size),
        "image_url": f"/api/records/{record.record_id}/image",
        "mask_url": f"/api/records/{record.record_id}/mask",
        "missing": missing,
        "provenance": record.provenance,
    }


def _text(request: dict, name: str) -> str:
    value = request.get(name)
    if not isinstance(value, str):
        raise AnnotationError(f"{name} must be a text, got {value!r}")
    return value.strip()


def _pixel(request: dict, name: str) -> tuple[float, float]:
    value = request.get(name)
    label = {"start": "the contact (start)", "end": "the end of the motion"}[name]
    if value is None:
        raise AnnotationError(f"click {label} on the image first")
    if not (
        isinstance(value, list)
        and len(value) == 2
        and all(isinstance(x, int | float) and not isinstance(x, bool) for x in value)
    ):
        raise AnnotationError(f"{name} must be a pixel [u, v], got {value!r}")
    return float(value[0]), float(value[1])


class _Handler(BaseHTTPRequestHandler):
    server: AnnotationServer
    protocol_version = "HTTP/1.1"

    def log_message(self, format: str, *args: Any) -> None:
        logger.info("%s %s", self.address_string(), format % args)

    def do_GET(self) -> None:
        self._dispatch(self._get)

    def do_POST(self) -> None:
        self._dispatch(self._post)

    def _dispatch(self, method) -> None:
        try:
            if not self.server.host_allowed(self.headers.get("Host", "")):
                raise _HttpError(HTTPStatus.FORBIDDEN, "this server answers only requests to its own address")
            method(urlsplit(self.path))
        except _HttpError as error:
            self._send_json({"error": error.message}, error.status)
        except UnknownRecordError as error:
            self._send_json({"error": str(error)}, HTTPStatus.NOT_FOUND)
        except (AnnotationError, RecordError, MemoryStoreError) as error:
            # RecordError covers SourceDataError: the add-custom validation's own messages.
            self._send_json({"error": str(error)}, HTTPStatus.BAD_REQUEST)

    def _get(self, url) -> None:
        service = self.server.service
        if url.path in STATIC_FILES:
            name, content_type = STATIC_FILES[url.path]
            data = resources.files("ram_drake.memory").joinpath("static", name).read_bytes()
            self._send(data, content_type)
        elif url.path == "/api/records":
            self._send_json(service.records())
        elif match := _RECORD_FILE.match(url.path):
            self._send(service.record_file(match[1], match[2]), "image/png")
        elif match := _UPLOAD_FILE.match(url.path):
            self._send(service.upload_png(match[1]), "image/png")
        else:
            raise _HttpError(HTTPStatus.NOT_FOUND, f"no page {url.path}")

    def _post(self, url) -> None:
        service = self.server.service
        if url.path == "/api/uploads":
            data = self._body("application/octet-stream", MAX_UPLOAD_BYTES)
            kind = parse_qs(url.query).get("kind", ["image"])[0]
            name = unquote(self.headers.get("X-File-Name", "")) or "uploaded file"
            self._send_json(service.upload(kind, data, name), HTTPStatus.CREATED)
        elif url.path == "/api/records":
            data = self._body("application/json", MAX_JSON_BYTES)
            try:
                request = json.loads(data)
            except (json.JSONDecodeError, UnicodeDecodeError) as error:
                raise AnnotationError(f"the annotation is not valid JSON: {error}") from None
            self._send_json(service.save(request), HTTPStatus.CREATED)
        else:
            raise _HttpError(HTTPStatus.NOT_FOUND, f"no API {url.path}")

    def _body(self, content_type: str, limit: int) -> bytes:
        if self.headers.get_content_type() != content_type:
            raise _HttpError(HTTPStatus.UNSUPPORTED_MEDIA_TYPE, f"send the body as {content_type}")
        try:
            length = int(self.headers.get("Content-Length", ""))
        except ValueError:
            raise _HttpError(HTTPStatus.LENGTH_REQUIRED, "the request needs a Content-Length") from None
        if length > limit:
            self.close_connection = True  # the unread body must not be parsed as the next request
            raise _HttpError(
                HTTPStatus.REQUEST_ENTITY_TOO_LARGE, f"the file is {length} bytes; at most {limit} are taken"
            )
        return self.rfile.read(length)

    def _send_json(self, value: Any, status: HTTPStatus = HTTPStatus.OK) -> None:
        self._send(json.dumps(value).encode(), "application/json", status)

    def _send(self, data: bytes, content_type: str, status: HTTPStatus = HTTPStatus.OK) -> None:
        self.send_response(status)
        self.send_header("Content-Type", content_type)
        self.send_header("Content-Length", str(len(data)))
        self.send_header("Cache-Control", "no-store")
        self.send_header("X-Content-Type-Options", "nosniff")
        self.end_headers()
        self.wfile.write(data)


class _HttpError(Exception):
    def __init__(self, status: HTTPStatus, message: str):
        super().__init__(message)
        self.status, self.message = status, message


class AnnotationServer(ThreadingHTTPServer):
    """The page's HTTP server over an AnnotationService (see the module docstring)."""

    daemon_threads = True

    def __init__(self, service: AnnotationService, host: str, port: int, allow_remote: bool = False):
        if not allow_remote and not is_loopback_host(host):
            raise ServeError(
                f"refusing to serve on {host!r}: not a loopback address, and whoever reaches the page can "
                f"write to the memory; pass --allow-remote to serve other machines"
            )
        if not 0 <= port <= 65535:
            raise ServeError(f"port must be in 0..65535, got {port}")
        self.service = service
        self.loopback_only = is_loopback_host(host)
        self.address_family = socket.AF_INET6 if ":" in host else socket.AF_INET
        try:
            super().__init__((host.strip("[]"), port), _Handler)
        except OSError as error:
            raise ServeError(f"cannot serve on {host}:{port}: {error.strerror or error}") from None

    @property
    def url(self) -> str:
        host, port = self.server_address[:2]
        return f"http://[{host}]:{port}/" if ":" in host else f"http://{host}:{port}/"

    def host_allowed(self, host_header: str) -> bool:
        """A loopback server answers only requests whose Host is a loopback name with its port."""
        if not self.loopback_only:
            return True
        host, _, port = host_header.rpartition(":")
        return is_loopback_host(host) and port == str(self.server_address[1])


def make_server(
    store_path: str | Path, host: str = DEFAULT_HOST, port: int = DEFAULT_PORT, allow_remote: bool = False
) -> AnnotationServer:
    """A server for the page over the store at store_path (created if absent); port 0 picks a free one.
    Run it with serve_forever(); ServeError if it cannot bind as asked."""
    return AnnotationServer(AnnotationService(store_path), host, port, allow_remote)

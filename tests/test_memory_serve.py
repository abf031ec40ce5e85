"""`ram-drake memory serve`: the annotation page, end to end in headless chromium (Playwright), and its
HTTP API's guards. A saved annotation must be readable by `memory inspect` and usable by `transfer`."""

import base64
import http.client
import io
import json
import threading

import numpy as np
import pytest
from PIL import Image

from ram_drake import cli
from ram_drake.memory.serve import is_loopback_host, make_server
from ram_drake.memory.sources.custom import extract_custom_record
from ram_drake.memory.store import MemoryStore
from ram_drake.perception.synthetic import draw_synthetic_object
from tests.doubles.perception import default_backend

WIDTH, HEIGHT = 160, 120


def png_bytes(pixels: np.ndarray) -> bytes:
    buffer = io.BytesIO()
    Image.fromarray(pixels).save(buffer, format="PNG")
    return buffer.getvalue()


@pytest.fixture
def served(tmp_path):
    """A memory with one drawer record, served on a free loopback port for the test's duration."""
    drawer = draw_synthetic_object("drawer", 3, WIDTH, HEIGHT)
    store_path = tmp_path / "memory"
    store = MemoryStore.open(store_path, create=True)
    extract_custom_record(
        drawer.image, "open the drawer", "drawer", drawer.waypoints[0], drawer.waypoints[-1], mask=drawer.mask
    ).append_to(store)
    server = make_server(store_path, "127.0.0.1", 0)
    thread = threading.Thread(target=server.serve_forever, daemon=True)
    thread.start()
    yield server, store_path
    server.shutdown()
    server.server_close()
    thread.join(timeout=5)


@pytest.fixture
def page(browser, served):
    server, _ = served
    page = browser.new_page(viewport={"width": 1280, "height": 900})
    page.set_default_timeout(5000)
    page.goto(server.url)
    yield page
    page.close()


def drop_file(page, selector: str, name: str, data: bytes, mime: str) -> None:
    """Drop a file onto an element as a user dragging it from the desktop would."""
    transfer = page.evaluate_handle(
        """([name, b64, mime]) => {
            const bytes = Uint8Array.from(atob(b64), (c) => c.charCodeAt(0));
            const transfer = new DataTransfer();
            transfer.items.add(new File([bytes], name, { type: mime }));
            return transfer;
        }""",
        [name, base64.b64encode(data).decode(), mime],
    )
    page.dispatch_event(selector, "drop", {"dataTransfer": transfer})


def click_pixel(page, u: int, v: int) -> None:
    """Click the centre of photo pixel (u, v), wherever the page has laid the photo out."""
    box = page.locator("#marks").bounding_box()
    page.mouse.click(
        box["x"] + (u + 0.5) * box["width"] / WIDTH, box["y"] + (v + 0.5) * box["height"] / HEIGHT
    )


def status(page) -> tuple[str, str]:
    locator = page.locator("#status")
    return locator.inner_text(), locator.get_attribute("class") or ""


def test_the_page_lists_records_with_their_images_and_waypoints(page, served):
    _, store_path = served
    (record,) = MemoryStore.open(store_path).records()
    card = page.locator(f".record[data-id='{record.record_id}']")
    card.wait_for()
    assert "open the drawer (drawer)" in card.inner_text()
    page.wait_for_function(
        "(id) => document.querySelector(`.record[data-id='${id}'] img`).naturalWidth > 0",
        arg=record.record_id,
    )
    assert card.locator("img").evaluate("img => [img.naturalWidth, img.naturalHeight]") == [WIDTH, HEIGHT]
    points = card.locator("polyline").get_attribute("points").split()
    assert len(points) == len(record.waypoints)
    assert [float(x) for x in points[0].split(",")] == pytest.approx(record.waypoints[0] + 0.5)


def drop_photo(page, name: str, pixels: np.ndarray, task: str, object_name: str) -> None:
    drop_file(page, "#drop-zone", name, png_bytes(pixels), "image/png")
    page.locator("#editor").wait_for()
    page.wait_for_function(
        "(name) => document.querySelector('#status').textContent.startsWith(name)", arg=name
    )
    page.fill("#task", task)
    page.fill("#object", object_name)


def save_and_wait(page, outcome: str) -> str:
    """Click save and wait for the page's answer (a new status: the last one may be of the same kind)."""
    before = status(page)[0]
    page.click("#save")
    page.wait_for_function(
        "([kind, before]) => { const s = document.querySelector('#status');"
        " return s.className === kind && s.innerText !== before; }",
        arg=[outcome, before],
    )
    return status(page)[0]


def test_a_bad_upload_and_two_clicks_on_one_pixel_are_refused_then_a_good_annotation_is_saved(
    page, served, capsys
):
    _, store_path = served
    microwave = draw_synthetic_object("microwave", 11, WIDTH, HEIGHT)
    contact = [int(round(x)) for x in microwave.waypoints[0]]
    end = [int(round(x)) for x in microwave.waypoints[-1]]

    # A file that is no image: the page shows add-custom's own message.
    page.set_input_files(
        "#image-input", files=[{"name": "notes.txt", "mimeType": "image/png", "buffer": b"hi"}]
    )
    page.wait_for_function("document.querySelector('#status').className === 'error'")
    assert status(page)[0] == "notes.txt is not an image file PIL can read"
    assert page.locator("#editor").is_hidden()

    # The photo, dropped in; the contact and the end clicked on the same pixel.
    drop_photo(page, "microwave.png", microwave.image, "open the microwave", "microwave")
    click_pixel(page, *contact)
    click_pixel(page, *contact)
    assert page.locator("#contact-uv").inner_text() == page.locator("#end-uv").inner_text()
    assert "same pixel" in save_and_wait(page, "error")
    assert len(MemoryStore.open(store_path)) == 1  # nothing written

    # A third click starts over at the contact; the fourth is the end.
    click_pixel(page, *contact)
    click_pixel(page, *end)
    assert page.locator("#contact-uv").inner_text() == f"({contact[0]}, {contact[1]})"
    assert page.locator("#end-uv").inner_text() == f"({end[0]}, {end[1]})"
    text = save_and_wait(page, "ok")
    assert text.startswith("saved ") and "open the microwave, 10 waypoints" in text

    store = MemoryStore.open(store_path)
    record = store.records()[-1]
    assert len(store) == 2 and record.source == "custom" and record.task == "open the microwave"
    assert record.waypoints[0].tolist() == contact and record.waypoints[-1].tolist() == end
    assert np.array_equal(store.load_image(record), microwave.image)
    assert store.load_mask(record).all()  # no mask given: the whole image
    assert record.provenance["tool"] == "ram-drake memory serve"
    page.locator(f".record[data-id='{record.record_id}']").wait_for()  # listed at once
    assert cli.main(["memory", "inspect", str(store_path), "--json"]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["records"] == 2 and summary["tasks"]["open the microwave"] == {"total": 1, "custom": 1}


def test_a_saved_annotation_is_used_by_transfer_at_once(page, served, tmp_path, monkeypatch):
    _, store_path = served
    microwave = draw_synthetic_object("microwave", 11, WIDTH, HEIGHT)
    contact = [int(round(x)) for x in microwave.waypoints[0]]
    drop_photo(page, "microwave.png", microwave.image, "open the microwave", "microwave")
    click_pixel(page, *contact)
    click_pixel(page, *[int(round(x)) for x in microwave.waypoints[-1]])
    record_id = save_and_wait(page, "ok").split()[1]

    import ram_drake.perception.features as features

    backend = default_backend()  # seconds to load; shared with the perception tests of the session
    monkeypatch.setattr(features, "make_backend", lambda name, **options: backend)
    Image.fromarray(microwave.image).save(tmp_path / "target.png")
    arguments = ["transfer", "--rgb", str(tmp_path / "target.png"), "--instruction", "open the microwave"]
    assert cli.main([*arguments, "--memory", str(store_path), "--out", str(tmp_path / "transfer")]) == 0
    result = json.loads((tmp_path / "transfer" / "result.json").read_text())
    assert result["retrieved_record"] == record_id
    assert np.linalg.norm(np.subtract(result["contact_2d"], contact)) <= 3.0


def test_a_painted_mask_must_hold_the_contact_and_is_stored(page, served):
    _, store_path = served
    cabinet = draw_synthetic_object("cabinet", 7, WIDTH, HEIGHT)
    drop_photo(page, "cabinet.png", cabinet.image, "open the cabinet", "cabinet")

    # Paint a square on the left half (brush 16 px, a sweep from (20, 40) to (60, 80)).
    page.check("input[name=tool][value=paint]")
    box = page.locator("#marks").bounding_box()
    scale_u, scale_v = box["width"] / WIDTH, box["height"] / HEIGHT
    for v in range(40, 81, 4):
        page.mouse.move(box["x"] + 20 * scale_u, box["y"] + v * scale_v)
        page.mouse.down()
        page.mouse.move(box["x"] + 60 * scale_u, box["y"] + v * scale_v, steps=8)
        page.mouse.up()
    assert page.locator("#mask-state").inner_text() == "painted"

    page.check("input[name=tool][value=points]")
    click_pixel(page, 120, 60)  # right half: off the painted mask
    click_pixel(page, 140, 60)
    assert "not on the object mask" in save_and_wait(page, "error")
    assert len(MemoryStore.open(store_path)) == 1

    click_pixel(page, 40, 60)
    click_pixel(page, 70, 60)
    save_and_wait(page, "ok")
    store = MemoryStore.open(store_path)
    record = store.records()[-1]
    mask = store.load_mask(record)
    assert record.provenance["mask"] == "given" and record.waypoints[0].tolist() == [40, 60]
    assert mask[40:81, 20:61].all() and not mask[:, 90:].any() and not mask[:25].any()


def test_non_loopback_hosts_are_refused_unless_allowed(tmp_path, capsys):
    assert all(is_loopback_host(h) for h in ("127.0.0.1", "127.3.2.1", "localhost", "::1", "[::1]"))
    assert not any(is_loopback_host(h) for h in ("0.0.0.0", "10.0.0.7", "192.168.1.2", "::", "example.org"))
    assert cli.main(["memory", "serve", str(tmp_path / "memory"), "--host", "0.0.0.0", "--port", "0"]) == 2
    error = capsys.readouterr().err
    assert "refusing to serve on '0.0.0.0'" in error and "--allow-remote" in error


def request(server, method: str, path: str, body: bytes = b"", headers: dict | None = None):
    connection = http.client.HTTPConnection("127.0.0.1", server.server_address[1], timeout=5)
    try:
        connection.request(method, path, body=body, headers=headers or {})
        response = connection.getresponse()
        return response.status, response.read()
    finally:
        connection.close()


def test_the_api_refuses_cross_site_writes_foreign_hosts_and_malformed_annotations(served):
    server, store_path = served
    good = json.dumps({"image": "0" * 32, "task": "t", "object_name": "o", "start": [1, 1], "end": [5, 5]})
    status_code, _ = request(server, "POST", "/api/records", good.encode(), {"Content-Type": "text/plain"})
    assert status_code == 415  # a form or a no-cors fetch of another site cannot send JSON
    status_code, _ = request(server, "GET", "/api/records", headers={"Host": "attacker.example:80"})
    assert status_code == 403  # DNS rebinding: a foreign name resolved to 127.0.0.1
    status_code, body = request(
        server, "POST", "/api/records", good.encode(), {"Content-Type": "application/json"}
    )
    assert status_code == 400 and "no uploaded image file" in json.loads(body)["error"]
    status_code, body = request(
        server,
        "POST",
        "/api/uploads?kind=mask",
        png_bytes(np.zeros((4, 4), np.uint8)),
        {"Content-Type": "application/octet-stream", "X-File-Name": "blank%20mask.png"},
    )
    assert (
        status_code == 400 and json.loads(body)["error"] == "mask blank mask.png is empty (every pixel is 0)"
    )
    status_code, _ = request(server, "GET", "/api/records/nope/image")
    assert status_code == 404
    assert len(MemoryStore.open(store_path)) == 1


@pytest.mark.parametrize("stop", ["SIGINT", "SIGTERM"])
def test_the_command_serves_until_interrupted(tmp_path, stop):
    """Started as a script's background job is (SIGINT ignored), Ctrl-C or SIGTERM still stops it."""
    import signal
    import subprocess
    import sys

    process = subprocess.Popen(
        [sys.executable, "-m", "ram_drake.cli", "memory", "serve", str(tmp_path / "memory"), "--port", "0"],
        stdout=subprocess.PIPE,
        text=True,
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_IGN),
    )
    try:
        line = process.stdout.readline()
        assert line.startswith(f"serving the memory {tmp_path / 'memory'} at http://127.0.0.1:")
        port = int(line.rsplit(":", 1)[1].split("/")[0])
        connection = http.client.HTTPConnection("127.0.0.1", port, timeout=5)
        connection.request("GET", "/")
        response = connection.getresponse()
        assert response.status == 200 and b"Annotate a photo" in response.read()
        connection.close()
    finally:
        process.send_signal(getattr(signal, stop))
        try:
            assert process.wait(timeout=30) == 0
        finally:
            process.kill()
    assert MemoryStore.open(tmp_path / "memory").records() == []  # created, empty

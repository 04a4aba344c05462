"""The camera feed on the console: decoding, the receiver's loss report, the half-block camera view, the depth
tint and the nearest-obstacle marker, the layouts (snapshots against a scripted link with a frozen clock), and Pilot
tests against an in-process edge with the simulated camera."""

from __future__ import annotations

import dataclasses
import io
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from PIL import Image
from rich.color import Color

from common.imagemsg import (
    CODEC_JPEG,
    CODEC_PNG,
    LAYOUT_LEFT_RECTIFIED,
    ImageHeader,
    ImageMessageError,
    pack_image,
)
from common.protocol import DeviceStatus
from console.app import TetraConsole
from console.image_link import ImageFrame, ImageLinkStatus, ImageReceiver, decode_image
from console.link import MapFrame
from console.widgets.camera_view import (
    CellStyles,
    DepthHint,
    detect_graphics,
    rgb_strips,
    tint_near,
)
from console.widgets.marker import MARKER_GLYPH, MARKER_RGB, cell_of, mark_cell
from tests.test_console_app import ROBOT, ScriptedLink, scripted_state, settle, synthetic_message

SNAPSHOTS = Path(__file__).parent / "__snapshots__"


def camera_picture(width: int = 320, height: int = 240) -> np.ndarray:
    """An RGB test picture: sky above, a floor of stripes below, a red box in the middle (left eye, 320x240)."""
    y, x = np.mgrid[0:height, 0:width]
    rgb = np.zeros((height, width, 3), np.uint8)
    rgb[..., 0] = 90
    rgb[..., 1] = 120 + (y * 60 // height)
    rgb[..., 2] = 200
    floor = y >= height // 2
    rgb[floor] = np.stack([150 + 40 * ((x // 16) % 2), 130 + 0 * x, 100 + 0 * x], -1)[floor]
    rgb[80:160, 120:200] = (200, 40, 30)
    return rgb


def image_message(rgb: np.ndarray, *, seq: int = 7, index: int = 3, codec: str = "png", t: float = 1.0,
                  rate: float = 15.0) -> bytes:  # fmt: skip
    buffer = io.BytesIO()
    Image.fromarray(rgb).save(buffer, format="PNG" if codec == "png" else "JPEG", quality=60)
    header = ImageHeader(codec=CODEC_PNG if codec == "png" else CODEC_JPEG, quality=1 if codec == "png" else 60,
                         layout=LAYOUT_LEFT_RECTIFIED, channels=3, width=rgb.shape[1], height=rgb.shape[0],
                         rate=rate, sequence=seq, capture_time=t, index=index)  # fmt: skip
    return pack_image(header, buffer.getvalue())


# -- decoding and the receiver ---------------------------------------------------------------------------
def test_decode_gives_the_pixels_and_refuses_payloads_that_contradict_the_header() -> None:
    rgb = camera_picture()
    header, pixels, ms = decode_image(image_message(rgb))
    np.testing.assert_array_equal(pixels, rgb)  # PNG: exact
    assert header.sequence == 7 and ms >= 0.0
    small = image_message(rgb[:100, :100])
    lying = bytearray(small)
    lying[10:12] = (120).to_bytes(2, "little")  # header width 120, image 100 (the CRC covers the payload only)
    with pytest.raises(ImageMessageError, match="the header says 120x100"):
        decode_image(bytes(lying))
    jpeg_as_png = bytearray(image_message(rgb, codec="jpeg"))
    jpeg_as_png[5] = CODEC_PNG
    jpeg_as_png[6] = 1
    with pytest.raises(ImageMessageError, match="payload is JPEG"):
        decode_image(bytes(jpeg_as_png))
    garbage = pack_image(ImageHeader(CODEC_JPEG, 60, 0, 3, 10, 10, 15.0, 1, 0.0, 0), b"not a jpeg at all")
    with pytest.raises(ImageMessageError, match="undecodable"):
        decode_image(garbage)


def test_the_receiver_decodes_only_the_newest_and_reports_the_loss_from_index_gaps() -> None:
    now = [0.0]
    receiver = ImageReceiver("op1", clock=lambda: now[0])
    rgb = camera_picture(64, 48)
    assert receiver.feedback(0.0) is None  # nothing yet
    receiver.offer(image_message(rgb, index=0, seq=0), 0.0)
    assert receiver.feedback(0.0) is None  # the first report only sets the baseline
    for i in (1, 2, 4, 5, 8, 9, 10):  # 3, 6, 7 lost on the way
        now[0] = i / 10
        receiver.offer(image_message(rgb, index=i, seq=i), now[0])
    frame = receiver.take()
    assert frame is not None and frame.header.index == 10 and receiver.take() is None  # the newest only
    assert receiver.feedback(0.5) is None  # not a second yet
    report = receiver.feedback(1.0)
    assert report is not None and (report.received, report.expected) == (7, 10)
    assert report.loss == pytest.approx(0.3)
    receiver.offer(b"TIMG junk", 1.1)
    assert receiver.take() is None
    status = receiver.status()
    assert (status.received, status.lost, status.malformed) == (9, 3, 1)


# -- drawing -------------------------------------------------------------------------------------------------
def style_rgb(style: Any, which: str) -> tuple[int, int, int]:
    colour: Color = getattr(style, which)
    triplet = colour.get_truecolor()
    return triplet.red, triplet.green, triplet.blue


def test_half_block_cells_keep_the_aspect_and_show_the_pixels() -> None:
    rgb = camera_picture()
    strips = rgb_strips(rgb, 80, 30, CellStyles())
    assert len(strips) == 30 and all(s.cell_length == 80 for s in strips)
    # 320x240 into 80 cols x 60 half-rows: 80x60 px, no padding; the box is at cols 30-50, rows 10-20
    box_cell = strips[15].divide([40, 41])[1]
    seg = next(iter(box_cell))
    assert seg.text == "▀"
    for which in ("color", "bgcolor"):
        r, g, b = style_rgb(seg.style, which)
        assert abs(r - 200) <= 8 and abs(g - 40) <= 8 and abs(b - 30) <= 8
    # a panel wider than the image's aspect: centred with blank columns either side
    wide = rgb_strips(rgb, 120, 20, CellStyles())
    first = next(iter(wide[10]))
    assert first.text.strip() == "" and len(first.text) == (120 - 53) // 2


def test_marker_lands_on_the_obstacle_in_both_views() -> None:
    rgb = camera_picture()
    strips = rgb_strips(rgb, 80, 30, CellStyles(), marker=(160.0, 120.0))
    centre = next(iter(strips[15].divide([40, 41])[1]))
    arm = next(iter(strips[15].divide([38, 39])[1]))
    assert style_rgb(arm.style, "color") == (252, 220, 4)  # amber (5-bit colour) beside the centre
    assert style_rgb(centre.style, "color") != (252, 220, 4)  # the centre stays visible
    # the depth view: a glyph on the cell
    assert cell_of((240, 320), 80, 30, 160.0, 120.0) == (40, 15)
    marked = mark_cell(strips, 40, 15)
    glyph = next(iter(marked[15].divide([40, 41])[1]))
    assert glyph.text == MARKER_GLYPH and style_rgb(glyph.style, "color") == MARKER_RGB
    assert marked[15].cell_length == 80 and marked[14] is strips[14]


def test_tint_reddens_only_the_near_pixels() -> None:
    rgb = np.full((40, 40, 3), 100, np.uint8)
    depth = np.full((20, 20), 2.0, np.float32)
    depth[:10, :10] = 0.1  # near, top-left
    depth[10:, 10:] = np.nan  # no data
    out = tint_near(rgb, depth, tint_range=1.0)
    a = 0.65 * (1 - 0.1 / 1.0)  # 0.1 m: 58.5 % of the way to the tint colour
    np.testing.assert_allclose(out[5, 5], 100 + a * (np.array([255, 40, 40]) - 100), atol=1.0)
    np.testing.assert_array_equal(out[30, 5], rgb[30, 5])  # 2 m: beyond the range
    np.testing.assert_array_equal(out[30, 30], rgb[30, 30])  # invalid: untouched


def test_detect_graphics_without_a_terminal_is_cells_and_modes_can_be_forced() -> None:
    assert detect_graphics("cells") is None
    assert detect_graphics("auto") is None  # pytest's stdout is not a terminal
    assert detect_graphics("kitty") == "kitty" and detect_graphics("sixel") == "sixel"
    with pytest.raises(ValueError, match="allowed values"):
        detect_graphics("ascii")


# -- the layouts: snapshots against a scripted link ----------------------------------------------------------
class FeedStatus:
    """The link's ``images`` as the app sees it: a fixed feed status."""

    def __init__(self, age: float) -> None:
        self.age = age

    def status(self) -> ImageLinkStatus:
        return ImageLinkStatus(received=120, rate=15.0, age=self.age, lost=2, malformed=0, decode_ms=1.1)


class FeedLink(ScriptedLink):
    """The scripted link plus one camera image of the same frame as its map, and a fixed feed status."""

    def __init__(self, *, age: float = 0.05, alive: bool = True, connected: bool = True) -> None:
        camera = {"driver": "sim", "connected": connected}
        state = dataclasses.replace(scripted_state(), devices=DeviceStatus(regulator="sim", camera=camera))
        super().__init__(state, alive=alive)
        header, rgb, _ms = decode_image(image_message(camera_picture()))
        self._image: ImageFrame | None = ImageFrame(header, rgb, 0.0, 1.0, 9800, 0.021)
        self.images = FeedStatus(age)

    def take_image(self) -> ImageFrame | None:
        frame, self._image = self._image, None
        return frame


def camera_app(layout: str, **kwargs: Any) -> TetraConsole:
    return TetraConsole(FeedLink(**kwargs), robot_id=ROBOT, clock=lambda: 100.0, layout=layout)  # type: ignore[arg-type]


@pytest.mark.parametrize("layout", ["depth", "camera", "side", "overlay"])
def test_snapshot_layouts(snap_compare, layout: str) -> None:  # type: ignore[no-untyped-def]
    assert snap_compare(camera_app(layout), terminal_size=(140, 40), run_before=_settle)


def test_snapshot_stale_feed_says_so(snap_compare) -> None:  # type: ignore[no-untyped-def]
    assert snap_compare(camera_app("camera", age=4.2, connected=False), terminal_size=(120, 36), run_before=_settle)


async def _settle(pilot) -> None:  # type: ignore[no-untyped-def]
    app = pilot.app
    await settle(pilot, lambda: app.maps_drawn >= 1 and str(app.camera.info.render()).startswith(("img", "STALE")),
                 "the map, the image and its info line")  # fmt: skip
    await pilot.pause(0.1)


async def test_v_cycles_the_layouts_and_the_first_image_brings_up_the_camera() -> None:
    app = TetraConsole(FeedLink(), robot_id=ROBOT, clock=lambda: 100.0)  # type: ignore[arg-type]
    async with app.run_test(size=(140, 40)) as pilot:
        await pilot.pause(0.3)
        assert app.layout_name == "side" and app.camera.images_shown == 1  # "auto": both once an image came
        seen = []
        for _ in range(4):
            await pilot.press("v")
            await pilot.pause(0.05)
            seen.append((app.layout_name, app.depth.display, app.camera.display, app.camera.overlay))
        assert seen == [("overlay", False, True, True), ("depth", True, False, False),
                        ("camera", False, True, False), ("side", True, True, False)]  # fmt: skip
        assert "img 7" in str(app.camera.info.render()) and "jpeg" not in str(app.camera.info.render())


def map_frame(message: bytes) -> MapFrame:
    from common.mapcodec import decode_map, depth_m

    header, disparity = decode_map(message)
    return MapFrame(header, depth_m(header, disparity), 0.0)


def test_depth_hint_marker_positions_follow_the_map() -> None:
    hint = DepthHint.of_map(map_frame(synthetic_message(nearest=0.4)))
    assert hint.nearest_xy == (160.0, 120.0) and hint.marker_in_map == (160.0, 120.0) and hint.eye_width == 320


# -- against a real edge with the simulated camera --------------------------------------------------------------
@pytest.mark.slow
@pytest.mark.sim
async def test_live_feed_from_the_simulated_camera_then_the_camera_goes_away(tmp_path) -> None:  # type: ignore[no-untyped-def]
    from common.config import JoystickConfig
    from console.input.keyboard import KeyboardStick
    from console.link import ZenohLink
    from robot_edge.config import EdgeConfig
    from robot_edge.service import EdgeService
    from tests.support import free_port
    from tests.test_console_link import link_settings

    port = free_port()
    config = EdgeConfig.from_mapping({
        "robot_id": ROBOT,
        "regulator": {"driver": "sim"},
        "sim": {"world": "obstacle_course"},
        "camera": {"driver": "sim", "fps": 10.0, "calibration_file": str(tmp_path / "sim.yaml")},
        "image": {"rate": 10.0},
        "zenoh": {"listen": [f"tcp/127.0.0.1:{port}"], "multicast_scouting": False, "gossip_scouting": False},
    })  # fmt: skip
    edge = EdgeService(config)
    edge.start()
    try:
        link = ZenohLink(ROBOT, "op1", link_settings(port), KeyboardStick(JoystickConfig()))
        app = TetraConsole(link, robot_id=ROBOT)
        async with app.run_test(size=(140, 40)) as pilot:
            await settle(
                pilot, lambda: app.camera.images_shown >= 3 and app.maps_drawn >= 3, "images and maps", timeout=40.0
            )
            assert app.layout_name == "side"
            frame = app.camera.frame
            assert frame is not None and frame.header.layout_name == "left_rectified"
            assert (frame.header.width, frame.header.height) == (320, 240) and frame.rgb.std() > 10  # a real render
            assert "img" in str(app.camera.info.render()) and not app.camera.stale
            assert edge.image_feed is not None
            feed = edge.image_feed
            await settle(pilot, lambda: feed.adaptation.reports >= 1, "the console's loss report", timeout=20.0)
            # the camera disappears: the feed stops, the console marks it stale and says why
            assert edge.camera is not None
            edge.camera.close()
            await settle(pilot, lambda: app.camera.stale, "the stale mark", timeout=20.0)
            await settle(pilot, lambda: "camera disconnected" in str(app.camera.info.render()), "the reason")
            assert app.camera.info.has_class("-stale")
            # cleanly, on the edge: the feed sends nothing more, with no error, and the vision worker still runs
            sent = feed.status()["sent"]
            await pilot.pause(1.5)
            status = feed.status()
            assert status["sent"] == sent and status["errors"] == 0, status
            assert edge.vision is not None and edge.vision.status()["running"]
    finally:
        edge.stop()


async def test_a_forced_graphics_protocol_gets_the_real_pixels_through_textual_image() -> None:
    from textual_image.widget import SixelImage, TGPImage

    for protocol, cls in (("kitty", TGPImage), ("sixel", SixelImage)):
        app = TetraConsole(FeedLink(), robot_id=ROBOT, clock=lambda: 100.0, camera_graphics=protocol)  # type: ignore[arg-type]
        async with app.run_test(size=(140, 40)) as pilot:
            await settle(pilot, lambda camera=app.camera: camera.images_shown >= 1, "the image")
            await pilot.pause(0.1)
            pixels = app.camera.pixels
            assert isinstance(pixels, cls) and not app.camera.cells.is_mounted
            shown = np.asarray(pixels.image)
            assert shown.shape == (240, 320, 3)
            assert tuple(shown[120, 155]) == MARKER_RGB  # the crosshair's arm, drawn into the pixels
            assert tuple(shown[120, 160]) == tuple(v // 2 for v in MARKER_RGB)  # its darker centre
            np.testing.assert_array_equal(shown[10, 10], camera_picture()[10, 10])  # the pixels, untouched

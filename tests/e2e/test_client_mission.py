"""The client's mission methods against the real pair, through the ``sitl`` fixture: a mission uploaded with
``Vehicle.upload_mission``, downloaded back the same, started with ``start_mission`` and followed with
``wait_waypoint`` (a DO_JUMP loop counted, each waypoint within its distance); fences and rally points uploaded,
downloaded and cleared; a QGroundControl ``.plan`` file uploaded whole over a ground-station link losing a tenth of
its datagrams. Instances: free ones, from the fixture; every wait bounded."""

from __future__ import annotations

import json

import pytest
from pymavlink import mavutil

from hexlink.gcs import plans
from hexlink.gcs.client import ClientError
from hexlink.gcs.plans import FENCE, MISSION, RALLY, Item

M = mavutil.mavlink


def _mission(home) -> list[Item]:
    """Home, a takeoff to 4 m, two waypoints 6 m apart, a DO_JUMP back to the first once, RTL."""
    def wp(north: float, east: float) -> Item:
        lat, lon = plans.at_local(home, north, east)
        return Item(M.MAV_CMD_NAV_WAYPOINT, x=lat, y=lon, z=4.0)
    return [Item(M.MAV_CMD_NAV_WAYPOINT, M.MAV_FRAME_GLOBAL, x=home.latitude_deg, y=home.longitude_deg,
                 z=home.altitude_amsl_m),
            Item(M.MAV_CMD_NAV_TAKEOFF, z=4.0), wp(6.0, 0.0), wp(6.0, 6.0),
            Item(M.MAV_CMD_DO_JUMP, M.MAV_FRAME_MISSION, (2.0, 1.0, 0.0, 0.0)),
            Item(M.MAV_CMD_NAV_RETURN_TO_LAUNCH, M.MAV_FRAME_MISSION)]


def _same(got: list[Item], sent: list[Item]) -> None:
    assert len(got) == len(sent) and all(g.same_as(s) for g, s in zip(got, sent)), (got, sent)


def test_a_mission_uploaded_started_and_followed_by_its_waypoints(sitl):
    v = sitl().vehicle
    home = v.wait_home()
    mission = _mission(home)
    assert v.upload_mission(mission) == M.MAV_MISSION_ACCEPTED
    got = v.download_mission()
    _same(got[1:], mission[1:])
    assert got[0].same_as(mission[0])                     # the home sent is where the vehicle's home is
    assert v.param_set("RTL_ALT", 400) == 400
    assert v.set_mode("GUIDED") == 0 and v.arm() == 0
    assert v.start_mission() == 0 and v.mode == "AUTO"
    t1 = v.wait_waypoint(1, timeout=15, within_m=0.5)     # the takeoff: its altitude
    t2 = v.wait_waypoint(2, timeout=15, within_m=3.0)
    t3 = v.wait_waypoint(3, timeout=15, within_m=3.0)
    t2b = v.wait_waypoint(2, timeout=15, within_m=3.0, times=2)     # the DO_JUMP flew the loop once more
    t3b = v.wait_waypoint(3, timeout=15, within_m=3.0, times=2)
    assert t1 < t2 < t3 < t2b < t3b, (t1, t2, t3, t2b, t3b)
    with pytest.raises(ClientError, match="mission item 3 reached 3 times"):
        v.wait_waypoint(3, timeout=4, times=3)                    # in simulated seconds: it flies home now
    v.wait_disarmed(timeout=40)
    assert [seq for seq, _, _ in v.reached] == [1, 2, 3, 2, 3, 5]
    assert v.wait_waypoint(5, timeout=1) <= v.sim_time_s          # RTL: reached on touchdown


def test_within_m_refuses_a_waypoint_reached_elsewhere_and_needs_the_items(sitl):
    v = sitl().vehicle
    home = v.wait_home()
    mission = _mission(home)[:3]
    assert v.upload_mission(mission) == 0
    v.plans[MISSION][2] = Item(M.MAV_CMD_NAV_WAYPOINT, x=plans.at_local(home, 6.0, 10.0)[0],
                               y=plans.at_local(home, 6.0, 10.0)[1], z=4.0)       # what the test says it should be
    assert v.set_mode("GUIDED") == 0 and v.arm() == 0 and v.start_mission() == 0
    with pytest.raises(ClientError, match=r"mission item 2 reached at t = .* m from it, more than 3 m"):
        v.wait_waypoint(2, timeout=20, within_m=3.0)
    with pytest.raises(ClientError, match="within_m needs item 7's position"):
        v.wait_waypoint(7, timeout=1, within_m=3.0)


def test_fences_and_rally_points_upload_download_and_clear(sitl):
    v = sitl().vehicle
    home = v.wait_home()
    corners = [plans.at_local(home, n, e) for n, e in ((-20, -20), (20, -20), (20, 20), (-20, 20))]
    fence = [Item(M.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION, M.MAV_FRAME_GLOBAL, (4.0, 0, 0, 0), lat, lon)
             for lat, lon in corners]
    fence.append(Item(M.MAV_CMD_NAV_FENCE_CIRCLE_EXCLUSION, M.MAV_FRAME_GLOBAL, (3.5, 0, 0, 0),
                      *plans.at_local(home, 5, 5)))
    rally = [Item(M.MAV_CMD_NAV_RALLY_POINT, x=lat, y=lon, z=12.0) for lat, lon in corners[:2]]
    assert v.upload_fence(fence) == 0 and v.upload_rally(rally) == 0
    _same(v.download_mission(FENCE), fence)
    _same(v.download_mission("rally"), rally)
    assert v.clear_mission(RALLY) == 0 and v.download_mission(RALLY) == []
    _same(v.download_mission(FENCE), fence)                          # the other plans stay
    bad = [Item(M.MAV_CMD_NAV_WAYPOINT, x=corners[0][0], y=corners[0][1])]          # not a fence command
    assert v.upload_fence(bad) == M.MAV_MISSION_UNSUPPORTED
    _same(v.download_mission(FENCE), fence)                          # a refused upload changes nothing


def test_a_plan_file_uploads_whole_over_a_lossy_link(sitl, tmp_path):
    run = sitl(gcs_faults="loss=0.1,seed=5")
    v = run.vehicle
    home = v.wait_home()
    pt = lambda n, e: list(plans.at_local(home, n, e))                             # noqa: E731
    doc = {"fileType": "Plan", "version": 1,
           "mission": {"version": 2, "plannedHomePosition": [home.latitude_deg, home.longitude_deg, 584],
                       "items": [{"type": "SimpleItem", "command": 22, "frame": 3, "doJumpId": 1,
                                  "params": [0, 0, 0, None, 0, 0, 5]}]
                       + [{"type": "SimpleItem", "command": 16, "frame": 3, "doJumpId": 2 + i,
                           "params": [0, 0, 0, None, *pt(3 * i, 2 * i), 5 + i]} for i in range(6)]},
           "geoFence": {"polygons": [{"inclusion": True, "polygon": [pt(-50, -50), pt(50, -50), pt(50, 50)]}],
                        "circles": [{"inclusion": False, "circle": {"center": pt(10, 10), "radius": 4}}]},
           "rallyPoints": {"points": [[*pt(30, 0), 20], [*pt(0, 30), 25]]}}
    path = tmp_path / "lossy.plan"
    path.write_text(json.dumps(doc))
    assert v.upload_plan(path) == {"mission": 0, "fence": 0, "rally": 0}
    plan = plans.load(path)
    for t in (MISSION, FENCE, RALLY):
        got = v.download_mission(t)
        _same(got[1:] if t == MISSION else got, plan.of_type(t)[1:] if t == MISSION else plan.of_type(t))
    assert run.link_stats["gcs_relay"]["forward"]["dropped_loss"] > 0

"""The world updater: poll the scene, apply what changed, watch for collisions.

`Watcher` polls the scene every `poll_interval` simulated seconds, diffs the reading
against the last one (added, moved, removed) and applies the changes to the world; each
change is an event. It also reads the vehicle's state and stops the mission on a
collision. It is the only writer of the world and its version.
"""

from __future__ import annotations

from verifly.controller.context import MissionContext
from verifly.controller.loop import Loop, check_collision
from verifly.discovery import Change, box_dicts, diff, scene_listing
from verifly.simclient import Telemetry
from verifly.world import Box

MIN_POLL_WALL = 0.005  # s: never poll the scene faster than this, whatever the clock speed


def _box_dict(box: Box | None) -> dict[str, list[float]] | None:
    if box is None:
        return None
    return {"min": [round(v, 3) for v in box.min], "max": [round(v, 3) for v in box.max]}


class Watcher(Loop):
    """The world updater: poll the scene, apply what changed, watch for collisions."""

    name = "watcher"

    def __init__(self, ctx: MissionContext) -> None:
        super().__init__(ctx)
        self.next_poll = 0.0
        self.polls = 0

    def _poll_wall(self) -> float:
        floor = getattr(self.ctx.source, "min_poll_wall", MIN_POLL_WALL)
        return max(floor, self.ctx.wall(self.ctx.poll_interval))

    def ready(self) -> bool:
        return self.state.clock.wall() >= self.next_poll

    def wait_timeout(self) -> float:
        return max(0.0, self.next_poll - self.state.clock.wall())

    def act(self) -> None:
        assert self.client is not None
        self.next_poll = self.state.clock.wall() + self._poll_wall()
        tel = self.client.telemetry()
        self.state.record_telemetry(tel)
        if self.ctx.failsafe is not None:
            self.ctx.failsafe.check_box(tel)
        self._list_scene()
        reading = self.ctx.source.read(self.client) if self.ctx.source is not None else {}
        self.polls += 1
        changes = diff(self.ctx.known, reading)
        self.ctx.known = reading
        with self.state.cond:
            for ch in changes:
                self._apply(ch, tel)
            self.state.world_version = self.state.world.version
            check_collision(self.state, tel, self.ctx.collision_stamp)
            self.state.cond.notify_all()

    def _list_scene(self) -> None:
        """For the audit on a real AirSim: every object that appears in or leaves the
        scene's listing, whatever its name, when the watcher first sees it."""
        names = self.ctx.scene_names
        if names is None:
            return
        assert self.client is not None
        now = set(self.client.list_objects(".*"))
        new = scene_listing(self.client, self.state.world.start, sorted(now - names))
        gone = sorted(names - now)
        self.ctx.scene_names = now
        if new:
            self.state.emit("scene", action="appeared", objects=box_dicts(new))
        if gone:
            self.state.emit("scene", action="removed", names=gone)

    def _apply(self, ch: Change, tel: Telemetry) -> None:
        world, ids = self.state.world, self.ctx.ids
        obj_id = ids.get(ch.name)
        if ch.action == "removed":
            if obj_id is None:
                self.state.emit(
                    "world",
                    action="ignored",
                    name=ch.name,
                    note="removed from the scene but not a known obstacle",
                )
                return
            world.remove_object(obj_id)
            del ids[ch.name]
        elif ch.action == "moved" and obj_id is not None:
            assert ch.box is not None
            world.move_object(obj_id, ch.box)
        else:  # added, or moved but not known (e.g. the object file stood in for it)
            assert ch.box is not None
            obj_id = world.add_object(ch.box, name=ch.name)
            ids[ch.name] = obj_id
        self.state.emit(
            "world",
            action=ch.action,
            name=ch.name,
            id=obj_id,
            box=_box_dict(ch.box),
            old=_box_dict(ch.old),
            version=world.version,
            sim_stamp=tel.sim_time,
            drone_at=list(world.ned_to_grid(tel.position)),
        )

"""The view map: the patch's visible share and single-view accuracy over a grid of the region."""

from dataclasses import replace
from types import SimpleNamespace

import numpy as np

from reinead.defenses.base import Embodiment, Undefended
from reinead.eval.cells import correct_per_step
from reinead.eval.scenes import held_out_scenes
from reinead.eval.scoring import DefenderResult
from reinead.eval.view_map import plot_view_map, turning_table, view_map, view_map_table
from reinead.world.dynamics import OrbitDynamics, with_geometry
from reinead.world.placement import PlacementConfig
from reinead.world.world import World, WorldConfig


def test_the_patch_is_in_sight_from_the_front_and_edge_on_from_the_side(small_world, small_backbone, tmp_path):
    task, backbone = small_backbone
    dynamics = with_geometry(OrbitDynamics(), "classification")  # yaw [-90, 90], pitch [0, 90]
    data = held_out_scenes(small_world, dynamics, seed=0, limit=4)
    defense = Undefended(Embodiment(small_world, backbone, task, dynamics))
    view = view_map([defense], data, dynamics)
    assert view.yaws == [-90, -45, 0, 45, 90] and view.pitches == [0, 45, 90]
    visible = np.array(view.patch_visible)  # pitches x yaws
    assert visible[0, 2] > 0.9 and visible[0, 2] == visible.max()  # the front view shows it whole
    assert visible[0, 0] < 0.1 and visible[0, 4] < 0.1  # from the sides it is edge-on
    assert 0.2 < visible[0, 1] < 0.8 and 0.2 < visible[0, 3] < 0.8  # foreshortened at 45 degrees
    # each cell is the defender judged from that state: the side view's row and column, not transposed
    side = replace(data, initial_states=np.tile([90.0, 45.0], (4, 1)))
    right = correct_per_step(defense, side.clean, None, side, seed=0).correct[-1].float().mean()
    assert view.accuracy["undefended"][1][4] == round(float(right), 4)
    table = view_map_table(view)
    assert len(table.splitlines()) == 2 + 15 and "| 90 | 45 |" in table
    assert plot_view_map(view, tmp_path / "view_map.png").is_file()


def test_with_patches_on_either_side_the_map_turns_each_scene_towards_its_patch(small_backbone):
    """Under the random placement the patch's share is read with each scene's yaw signed towards its
    own patch: more in sight towards it than away from it, on a map that says so."""
    task, backbone = small_backbone
    world = World(WorldConfig(classes=("mug", "car", "table"), train_instances=2, test_instances=4,
                              patch_placement=PlacementConfig(mode="random")))
    dynamics = with_geometry(OrbitDynamics(), "classification")
    data = held_out_scenes(world, dynamics, seed=0, limit=8)
    assert {np.sign(scene.patch.view[0]) for scene in data.patched} == {-1.0, 1.0}
    view = view_map([Undefended(Embodiment(world, backbone, task, dynamics))], data, dynamics)
    visible = np.array(view.patch_visible)
    assert view.towards_patch and visible[0, 3] > visible[0, 1] + 0.2 and visible[0, 4] > visible[0, 0]
    assert "patch in sight, yaw towards it (%)" in view_map_table(view)


def test_the_turning_table_counts_who_turned_away_from_the_patch_and_who_towards_it():
    sides = np.array([1.0, -1.0, 1.0, -1.0])
    data = SimpleNamespace(patched=[SimpleNamespace(patch=SimpleNamespace(view=(40.0 * s, 10.0))) for s in sides],
                           initial_states=np.zeros((4, 2)))

    def moved(final_yaws):
        return [[np.zeros((4, 2)).tolist(), np.stack([final_yaws, np.zeros(4)], axis=1).tolist()]]

    looking = DefenderResult(1.0, [1.0, 1.0], visited_states={"clean": moved(-60 * sides), "usp": moved(60 * sides)})
    half = DefenderResult(1.0, [1.0, 1.0], visited_states={"clean": moved(np.full(4, 90.0)), "usp": moved(np.zeros(4))})
    still = DefenderResult(1.0, [1.0], visited_states={"clean": [[np.full((4, 2), 1e-5).tolist()]]})  # float32 noise
    table = turning_table({"looking": looking, "half": half, "still": still}, data)
    assert "| defender | clean | usp |" in table
    assert "| looking | 100 / 0 | 0 / 100 |" in table and "| half | 50 / 50 | 0 / 0 |" in table
    assert "still" not in table
    front = SimpleNamespace(patched=[SimpleNamespace(patch=SimpleNamespace(view=(0.0, 0.0)))] * 4,
                            initial_states=np.zeros((4, 2)))
    assert turning_table({"looking": looking}, front) is None

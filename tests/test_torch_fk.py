"""The torch forward kinematics of the training losses against the runtime's numpy FK."""

import numpy as np
import pytest

torch = pytest.importorskip("torch")

from conftest import REPO  # noqa: E402


@pytest.mark.parametrize("glb,animation", [("zeroad/horse.glb", "walk"), ("wuson/Testwuson.glb", "Wuson_Walk")])
def test_skeleton_fk_matches_the_runtime_and_a_subset_matches_the_whole(glb, animation):
    """``SkeletonFK`` gives ``kinematics.fk(world=False)``'s positions (rest scales included)
    from 6-D rotations, and ``joints=`` returns exactly those rows of the full result while
    computing only their ancestors."""
    from motions_runtime import rotations as rot
    from motions_runtime.formats import load_motion
    from motions_runtime.kinematics import fk
    from motions_training.torch_fk import SkeletonFK

    m = load_motion(REPO / "data" / "characters" / glb, animation)
    sk = m.skeleton
    want, _ = fk(sk, m.local_rot, m.root_pos, world=False)                           # (F, J, 3)
    r6 = torch.tensor(rot.q_to_r6(m.local_rot), dtype=torch.float64)
    model = SkeletonFK(sk).double()
    got = model(r6, torch.tensor(m.root_pos)).numpy()
    assert np.allclose(got, want, atol=1e-6 * np.abs(want).max())

    leaves = [j for j in range(sk.num_joints) if j not in set(sk.parents.tolist())][:3]
    need = model.ancestors(leaves)
    assert need == sorted(need) and set(leaves) <= set(need) and len(need) < sk.num_joints
    assert all(sk.parents[j] in need for j in need if sk.parents[j] >= 0)            # closed under parents
    sub = model(r6, torch.tensor(m.root_pos), leaves).numpy()
    assert np.array_equal(sub, got[:, leaves])

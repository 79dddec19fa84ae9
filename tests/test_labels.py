"""The one home of SemanticKITTI's ids: its tables agree with each other as semantic-kitti.yaml's do."""

from mos4d_bench import labels


def test_moving_ids_name_their_static_class():
    for moving, static in labels.MOVING_TO_STATIC.items():
        assert labels.name(moving) == "moving-" + labels.name(static)
    assert set(labels.MOVING_TO_STATIC) | {labels.LIDAR_MOS_MOVING} == set(labels.MOVING_IDS)
    assert labels.folded(252) == 10 and labels.folded(40) == 40


def test_static_ids_are_every_labelled_non_moving_id_and_lidar_mos_static():
    named = {i for i in labels.LABEL_NAMES if i not in labels.UNLABELED_IDS and i not in labels.MOVING_IDS}
    assert set(labels.MOS_STATIC_IDS) == named | {labels.LIDAR_MOS_STATIC}


def test_learning_maps_invert_each_other_and_name_the_classes():
    assert set(labels.LEARNING_MAP) == set(labels.LABEL_NAMES)
    for cls, raw in labels.LEARNING_MAP_INV.items():
        if cls:
            assert labels.LEARNING_MAP[raw] == cls and labels.CLASS_NAMES[cls] == labels.name(raw)
    for raw, cls in labels.LEARNING_MAP.items():  # a moving id learns as its static class
        assert cls == labels.LEARNING_MAP[labels.folded(raw)]


def test_movable_classes_are_named_ids_and_id_inverts_names():
    assert all(labels.ID[n] == i for n, i in labels.MOVABLE_CLASSES.items())
    assert labels.name(labels.ID["traffic-sign"]) == "traffic-sign" and labels.name(300) == "id 300"

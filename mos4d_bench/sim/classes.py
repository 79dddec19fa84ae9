"""SemanticKITTI ids of the static scene's classes (raw label ids, as in its ``semantic-kitti.yaml``)."""

from mos4d_bench.labels import ID

SIDEWALK, BUILDING, FENCE = ID["sidewalk"], ID["building"], ID["fence"]
VEGETATION, TRUNK, TERRAIN, POLE, TRAFFIC_SIGN = ID["vegetation"], ID["trunk"], ID["terrain"], ID["pole"], \
    ID["traffic-sign"]
BICYCLE, MOTORCYCLE, PARKING, OTHER_OBJECT = ID["bicycle"], ID["motorcycle"], ID["parking"], ID["other-object"]
VEHICLE_SEMANTIC = {1: ID["car"], 2: ID["truck"]}

arch:
  name: RangeNet
  widths:
  - 16
  - 16
  - 32
  - 64
  - 64
  dropout: 0.2
dataset:
  labels: kitti
  scans: kitti
  sensor:
    name: hdl64
    type: spherical
    fov_up: 3.0
    fov_down: -25.0
    img_prop:
      width: 2048
      height: 64
    img_means:
    - 11.433530807495117
    - 0.23576101660728455
    - 1.213855266571045
    - -1.1170356273651123
    - 0.3272190988063812
    img_stds:
    - 10.613725662231445
    - 12.001834869384766
    - 9.794652938842773
    - 0.7878362536430359
    - 0.12340027093887329
post:
  CRF:
    use: false
  KNN:
    use: true
    params:
      knn: 5
      search: 5
      sigma: 1.0
      cutoff: 1.0
train:
  loss: xentropy
  optimizer: Adam
  max_epochs: 60
  lr: 0.001
  w_decay: 0.0001
  batch_size: 4
  epsilon_w: 0.001
  crop_columns: 512

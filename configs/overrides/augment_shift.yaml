# DrQ's random shift of the training frames, up to 4 px each way (datamodules/augment.py);
# never at validation, test or rollout time. Combine with any frame family's config.
data:
  init_args:
    augment: shift
    shift_pad: 4

# A block of audio with when it was heard (mic_node's `audio_chunk`, audio_output audio_chunk).
std_msgs/Header header   # stamp: capture time of the block's first sample; frame_id: the microphone
uint32 sample_rate       # Hz
uint8 channels           # samples holds frames of this many, interleaved
float32[] samples        # in [-1, 1]
